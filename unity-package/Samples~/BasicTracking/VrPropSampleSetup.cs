// vrprops sample: puts a Tracked Prop on a GameObject at play time and shows its status.
// Import the sample (Package Manager > VR Props > Samples), copy a prop folder (e.g. the
// repository's tests/data/sponge.vrprop) to Assets/StreamingAssets, drop this on an empty
// GameObject and press Play. With "Use Synthetic Source" on, no camera is needed: the prop moves
// and deforms along a known path. "Prop Model" is optional: without one the component builds the
// prop's mesh from its folder.
using UnityEngine;

namespace VrProps.Samples
{
    using VrProps.Unity;

    /// <summary>Sets up tracking of one prop in the open scene.</summary>
    public sealed class VrPropSampleSetup : MonoBehaviour
    {
        [Tooltip("The prop folder under StreamingAssets (built with Tools/VR Props/Build Prop...).")]
        public string propPath = "sponge.vrprop";

        [Tooltip("Optional: a model of the prop with a SkinnedMeshRenderer below it (e.g. from Create Prop Object). Empty: the mesh is built from the prop folder.")]
        public GameObject propModel;

        [Tooltip("Prop Model was imported from model.glb with glTFast (not built by Create Prop Object).")]
        public bool modelImportedFromGltf;

        [Tooltip("On: the synthetic source (no camera). Off: the first RealSense camera.")]
        public bool useSyntheticSource = true;

        TrackedProp tracker;

        void Awake()
        {
            GameObject model = propModel != null ? propModel : new GameObject("VR Props sample prop");
            // Configured while inactive: the component opens on enable, with the fields it has then.
            bool wasActive = model.activeSelf;
            model.SetActive(false);
            tracker = model.AddComponent<TrackedProp>();
            tracker.propPath = propPath;
            tracker.meshImportedFromGltf = propModel != null && modelImportedFromGltf;
            tracker.source = useSyntheticSource ? TrackedProp.Source.Synthetic : TrackedProp.Source.Camera;
            // The camera sits where this GameObject is; the prop appears in front of it (+z).
            tracker.cameraTransform = transform;
            tracker.onTrackingLost.AddListener(() => Debug.Log("VR Props sample: tracking lost"));
            tracker.onTrackingFound.AddListener(() => Debug.Log("VR Props sample: tracking found"));
            model.SetActive(propModel == null || wasActive);
        }

        void OnGUI()
        {
            if (tracker == null)
            {
                return;
            }
            string text = !string.IsNullOrEmpty(tracker.LastError)
                ? "VR Props: " + tracker.LastError
                : tracker.State == null ? "VR Props: " + tracker.Phase + ", waiting for the first frame"
                : "VR Props: " + tracker.State.Status + ", frame " + tracker.State.Frame + ", " + tracker.State.TotalMs.ToString("F1") + " ms";
            GUI.Label(new Rect(10f, 10f, 800f, 24f), text);
        }
    }
}
