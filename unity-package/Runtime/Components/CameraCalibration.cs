// vrprops Unity component: registers the RealSense camera to the VR space from point pairs.
using System;
using UnityEngine;
using UnityEngine.Events;
using UnityEngine.XR;

namespace VrProps.Unity
{
    /// <summary>
    /// Places the RealSense camera in the VR space (docs: "Calibrating the camera"). Each pair is
    /// one point seen two ways: on the tracked prop (its position from the camera, plus
    /// <see cref="markOnProp"/> turned with it) and in the world (<see cref="pointer"/>: an XR
    /// controller's tip touching the prop's marked spot, or a controller held rigidly against
    /// the prop). After 3 or more pairs spread over the space the camera sees, the native solver
    /// (RANSAC + Kabsch + refinement, robust to a wrong pair) gives the camera's pose in the world
    /// and the residual; <see cref="Apply"/> moves <see cref="cameraTransform"/> there and
    /// <see cref="Save"/> keeps it in a <see cref="CameraCalibrationAsset"/>, loaded at start next
    /// time. Capture with the controller's trigger (<see cref="useControllerTrigger"/>), a UI
    /// button calling <see cref="CapturePair"/>, or an input action. Main thread only.
    /// </summary>
    [AddComponentMenu("VR Props/Camera Calibration")]
    public sealed class CameraCalibration : MonoBehaviour
    {
        [Tooltip("The tracked prop whose position gives the camera-side point.")]
        public TrackedProp prop;

        [Tooltip("The world-side point: a controller's tip (or any tracked Transform) at the prop's marked spot.")]
        public Transform pointer;

        [Tooltip("Where the marked spot is on the prop, metres, in the prop object's local axes (zero: its centroid, for a controller held rigidly with its origin there).")]
        public Vector3 markOnProp;

        [Tooltip("The camera's Transform to move (empty: the prop's cameraTransform).")]
        public Transform cameraTransform;

        [Tooltip("Pairs to collect before applying on its own (3 at least; 8 to 12 spread over the view is good).")]
        [Range(3, 50)]
        public int pairsWanted = 8;

        [Tooltip("Least distance between a new pair's world point and the last one's, metres: pairs close together do not fix the rotation.")]
        public float minSpacing = 0.05f;

        [Tooltip("Capture a pair on the controller's trigger press.")]
        public bool useControllerTrigger = true;

        [Tooltip("The controller whose trigger captures.")]
        public XRNode controller = XRNode.RightHand;

        [Tooltip("Where Save keeps the result; applied at start when it holds one.")]
        public CameraCalibrationAsset saveTo;

        [Tooltip("Raised after each solve (3 pairs or more).")]
        public UnityEvent onSolved = new UnityEvent();

        CameraRegistration registration;
        Vector3 lastWorld;
        bool triggerWasDown;

        /// <summary>Pairs collected.</summary>
        public int Pairs
        {
            get { return registration != null ? registration.Count : 0; }
        }

        /// <summary>True once a solve succeeded.</summary>
        public bool Solved { get; private set; }

        /// <summary>The solved camera position in the world, metres.</summary>
        public Vector3 CameraPosition { get; private set; }

        /// <summary>The solved camera rotation in the world.</summary>
        public Quaternion CameraRotation { get; private set; }

        /// <summary>RMS distance of the pairs that agree with the solution, millimetres.</summary>
        public float ResidualMm { get; private set; }

        /// <summary>What the user should do now (shown by <see cref="OnGUI"/>).</summary>
        public string Instructions { get; private set; }

        void Start()
        {
            LoadSaved();
        }

        /// <summary>Applies <see cref="saveTo"/> when it holds a solution (Start calls it); returns whether it did.</summary>
        public bool LoadSaved()
        {
            Instructions = Next();
            if (saveTo == null || !saveTo.valid || Target() == null)
            {
                return false;
            }
            saveTo.ApplyTo(Target());
            return true;
        }

        void OnDestroy()
        {
            ResetPairs();
        }

        void Update()
        {
            if (!useControllerTrigger)
            {
                return;
            }
            bool down;
            InputDevice d = InputDevices.GetDeviceAtXRNode(controller);
            if (d.isValid && d.TryGetFeatureValue(CommonUsages.triggerButton, out down))
            {
                if (down && !triggerWasDown)
                {
                    CapturePair();
                }
                triggerWasDown = down;
            }
        }

        Transform Target()
        {
            if (cameraTransform != null)
            {
                return cameraTransform;
            }
            return prop != null ? prop.cameraTransform : null;
        }

        /// <summary>
        /// The camera-side point of a state, Unity axes, metres: the tracked centroid plus the
        /// mark turned by the tracked rotation (the prop's local axes are its built mesh's).
        /// </summary>
        public static Vector3 CameraPoint(TrackState s, Vector3 markOnProp)
        {
            Float3 p = CameraFrame.ToUnityPosition(s.Position);
            Quat q = CameraFrame.ToUnityRotation(s.Rotation);
            return new Vector3(p.X, p.Y, p.Z) + new Quaternion(q.X, q.Y, q.Z, q.W) * markOnProp;
        }

        /// <summary>
        /// Adds the pair of this moment when the prop is measured (tracking) and the pointer is
        /// <see cref="minSpacing"/> from the last pair; solves from 3 pairs on, applies at
        /// <see cref="pairsWanted"/>. Returns whether a pair was added; <see cref="Instructions"/>
        /// says why not.
        /// </summary>
        public bool CapturePair()
        {
            return CapturePair(prop != null ? prop.State : null);
        }

        /// <summary>As <see cref="CapturePair()"/> with the camera-side state <paramref name="s"/> (a replay, a test).</summary>
        public bool CapturePair(TrackState s)
        {
            if (pointer == null || s == null || !s.Valid || s.Status != TrackStatus.Tracking)
            {
                Instructions = pointer == null
                    ? "Set the pointer (the controller's tip) first."
                    : "The prop is not tracked now: hold it in the camera's view and try again.";
                return false;
            }
            Vector3 world = pointer.position;
            if (Pairs > 0 && (world - lastWorld).magnitude < minSpacing)
            {
                Instructions = "Move the prop at least " + (100f * minSpacing).ToString("0") + " cm from the last point, then capture.";
                return false;
            }
            if (registration == null)
            {
                registration = new CameraRegistration();
            }
            Vector3 cam = CameraPoint(s, markOnProp);
            registration.AddPair(new Float3(cam.x, cam.y, cam.z), new Float3(world.x, world.y, world.z));
            lastWorld = world;
            if (Pairs >= 3)
            {
                Solve();
            }
            if (Solved && Pairs >= pairsWanted)
            {
                Apply();
            }
            Instructions = Next();
            return true;
        }

        /// <summary>Solves from the pairs so far (3 at least); false, with the reason in <see cref="Instructions"/>, when it cannot.</summary>
        public bool Solve()
        {
            if (registration == null || registration.Count < 3)
            {
                Instructions = "Capture at least 3 pairs.";
                return false;
            }
            try
            {
                Quat r;
                Float3 t;
                float rms = registration.Solve(out r, out t);
                CameraRotation = new Quaternion(r.X, r.Y, r.Z, r.W);
                CameraPosition = new Vector3(t.X, t.Y, t.Z);
                ResidualMm = 1000f * rms;
                Solved = true;
                onSolved.Invoke();
                return true;
            }
            catch (VrPropsException e)
            {
                Solved = false;
                Instructions = "Not solved yet (" + e.Message + "): spread the points out, off one line.";
                return false;
            }
        }

        /// <summary>Moves the camera's Transform to the solution.</summary>
        public void Apply()
        {
            Transform t = Target();
            if (!Solved || t == null)
            {
                return;
            }
            t.position = CameraPosition;
            t.rotation = CameraRotation;
        }

        /// <summary>Keeps the solution in <see cref="saveTo"/> (save the project to write the asset).</summary>
        public bool Save()
        {
            if (!Solved || saveTo == null)
            {
                return false;
            }
            saveTo.Set(CameraPosition, CameraRotation, ResidualMm, Pairs);
            return true;
        }

        /// <summary>Forgets the pairs (the applied pose stays).</summary>
        public void ResetPairs()
        {
            if (registration != null)
            {
                registration.Dispose();
                registration = null;
            }
            Solved = false;
            Instructions = Next();
        }

        string Next()
        {
            if (Pairs < 3)
            {
                return "Step " + (Pairs + 1) + ": hold the prop still where the camera sees it, touch its mark with the controller's tip, press the trigger (" + Pairs + " of " + pairsWanted + " pairs).";
            }
            string res = Solved ? " Residual " + ResidualMm.ToString("0.0") + " mm." : "";
            if (Pairs < pairsWanted)
            {
                return "Pair " + Pairs + " of " + pairsWanted + "." + res + " Move the prop to another place (near, far, left, right, high, low) and capture again.";
            }
            return "Calibrated from " + Pairs + " pairs." + res + " Save to keep it; under 5 mm is good, over 10 mm: reset and capture again.";
        }

        void OnGUI()
        {
            GUI.Label(new Rect(10f, 10f, 640f, 60f), "VR Props camera calibration: " + Instructions);
        }
    }
}
