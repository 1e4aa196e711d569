// vrprops editor: the Tracked Prop's inspector shows where it is and its last error.
using UnityEditor;
using VrProps.Unity;

namespace VrProps.EditorTools
{
    /// <summary>
    /// The default inspector of <see cref="TrackedProp"/> with a status box under it: its phase
    /// (opening on the worker, starting, running, failed), the latest state's status, frame and
    /// latency, or the last error. Repaints while playing so the status stays current.
    /// </summary>
    [CustomEditor(typeof(TrackedProp))]
    public sealed class TrackedPropEditor : Editor
    {
        /// <summary>The status line of <paramref name="c"/> and how to show it.</summary>
        public static string Status(TrackedProp c, out MessageType type)
        {
            if (!string.IsNullOrEmpty(c.LastError))
            {
                type = MessageType.Error;
                return c.Phase + ": " + c.LastError;
            }
            type = MessageType.Info;
            TrackState s = c.State;
            if (s == null)
            {
                return c.Phase == TrackedProp.OpenPhase.Idle ? "Not running (enter Play mode)." : c.Phase + ": waiting for the first frame.";
            }
            return c.Phase + ", " + s.Status + ": frame " + s.Frame + ", arrival to pose " + s.TotalMs.ToString("F1") + " ms, dropped " + s.Dropped;
        }

        /// <inheritdoc/>
        public override void OnInspectorGUI()
        {
            DrawDefaultInspector();
            var c = (TrackedProp)target;
            MessageType type;
            string text = Status(c, out type);
            EditorGUILayout.HelpBox(text, type);
            if (EditorApplication.isPlaying)
            {
                Repaint();
            }
        }
    }
}
