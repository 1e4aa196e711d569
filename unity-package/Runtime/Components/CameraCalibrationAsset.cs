// vrprops Unity asset: a saved camera calibration.
using System;
using UnityEngine;

namespace VrProps.Unity
{
    /// <summary>
    /// The camera's pose in the VR space as <see cref="CameraCalibration"/> solved it: create one
    /// with Assets/Create/VR Props/Camera Calibration, assign it to the component's
    /// <c>saveTo</c>, and it is applied at start. Plain data; main thread.
    /// </summary>
    [CreateAssetMenu(fileName = "CameraCalibration", menuName = "VR Props/Camera Calibration")]
    public sealed class CameraCalibrationAsset : ScriptableObject
    {
        /// <summary>True once it holds a solution.</summary>
        public bool valid;
        /// <summary>The camera's position in the world, metres.</summary>
        public Vector3 position;
        /// <summary>The camera's rotation in the world.</summary>
        public Quaternion rotation = Quaternion.identity;
        /// <summary>RMS residual of the pairs that agreed, millimetres.</summary>
        public float residualMm;
        /// <summary>Pairs it was solved from.</summary>
        public int pairs;
        /// <summary>When, ISO 8601 UTC.</summary>
        public string solvedAt = "";

        /// <summary>Keeps a solution.</summary>
        public void Set(Vector3 cameraPosition, Quaternion cameraRotation, float residual, int pairCount)
        {
            position = cameraPosition;
            rotation = cameraRotation;
            residualMm = residual;
            pairs = pairCount;
            solvedAt = DateTime.UtcNow.ToString("o");
            valid = true;
        }

        /// <summary>Moves <paramref name="camera"/> to the saved pose (nothing when invalid or null).</summary>
        public void ApplyTo(Transform camera)
        {
            if (!valid || camera == null)
            {
                return;
            }
            camera.position = position;
            camera.rotation = rotation;
        }
    }
}
