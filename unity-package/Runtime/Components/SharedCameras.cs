// vrprops Unity helper: the cameras Tracked Props share, by source.
using System;
using System.Collections.Generic;

namespace VrProps.Unity
{
    /// <summary>
    /// The shared cameras of the scene, one per source (<see cref="TrackerSource.DeviceKey"/>:
    /// the same serial, file or synthetic seed), counted by the components using them: the first
    /// <see cref="Acquire"/> opens the camera, the last <see cref="Release"/> frees it. Main thread
    /// only, as the components that call it.
    /// </summary>
    public static class SharedCameras
    {
        sealed class Entry
        {
            internal VrPropCamera Camera;
            internal int Users;
        }

        static readonly Dictionary<string, Entry> open = new Dictionary<string, Entry>();

        /// <summary>The camera of <paramref name="source"/>, opened on first use; pair with <see cref="Release"/>.</summary>
        /// <exception cref="VrPropsException">The camera cannot be opened.</exception>
        public static VrPropCamera Acquire(TrackerSource source)
        {
            if (source == null)
            {
                throw new ArgumentNullException("source");
            }
            string key = source.DeviceKey();
            Entry e;
            if (!open.TryGetValue(key, out e))
            {
                e = new Entry { Camera = VrPropCamera.Open(source) };
                open[key] = e;
            }
            e.Users++;
            return e.Camera;
        }

        /// <summary>Gives back one use of the camera of <paramref name="key"/>; the last frees it (its trackers keep the native camera until they are freed).</summary>
        public static void Release(string key)
        {
            Entry e;
            if (key == null || !open.TryGetValue(key, out e))
            {
                return;
            }
            if (--e.Users <= 0)
            {
                open.Remove(key);
                e.Camera.Dispose();
            }
        }

        /// <summary>Components using the camera of <paramref name="key"/> (0: not open).</summary>
        public static int Users(string key)
        {
            Entry e;
            return key != null && open.TryGetValue(key, out e) ? e.Users : 0;
        }
    }
}
