// vrprops sample: puts a Tracked Prop component on a model at play time and shows its status.
// Import the sample (Package Manager > VR Props > Samples), drop this on an empty GameObject,
// drag your imported model.glb (with its SkinnedMeshRenderer) into "Prop Model", and press Play.
// With "Use Synthetic Source" on, no camera is needed: the prop moves along a known path.
using UnityEngine;

namespace VrProps.Samples
{
    using VrProps.Unity;

    /// <summary>Sets up tracking of one prop in the open scene.</summary>
    public sealed class VrPropSampleSetup : MonoBehaviour
    {
        [Tooltip("The prop folder under StreamingAssets (built with Tools/VR Props/Build Prop...).")]
        public string propPath = "sponge.vrprop";

        [Tooltip("The imported model.glb of the prop (a GameObject with a SkinnedMeshRenderer below it).")]
        public GameObject propModel;

        [Tooltip("On: the synthetic source (no camera). Off: the first RealSense camera.")]
        public bool useSyntheticSource = true;

        TrackedProp tracker;

        void Awake()
        {
            if (propModel == null)
            {
                Debug.LogError("VR Props sample: set Prop Model to the imported model.glb", this);
                return;
            }
            tracker = propModel.AddComponent<TrackedProp>();
            tracker.propPath = propPath;
            tracker.source = useSyntheticSource ? TrackedProp.Source.Synthetic : TrackedProp.Source.Camera;
            // The camera sits where this GameObject is; the prop appears in front of it (+z).
            tracker.cameraTransform = transform;
            tracker.onTrackingLost.AddListener(() => Debug.Log("VR Props sample: tracking lost"));
            tracker.onTrackingFound.AddListener(() => Debug.Log("VR Props sample: tracking found"));
        }

        void OnGUI()
        {
            if (tracker == null)
            {
                return;
            }
            string text = !string.IsNullOrEmpty(tracker.LastError)
                ? "VR Props: " + tracker.LastError
                : tracker.State == null ? "VR Props: waiting for the first frame"
                : "VR Props: " + tracker.State.Status + ", frame " + tracker.State.Frame + ", " + tracker.State.TotalMs.ToString("F1") + " ms";
            GUI.Label(new Rect(10f, 10f, 800f, 24f), text);
        }
    }
}
