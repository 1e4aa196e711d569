// vrprops Unity helper: the cameras Tracked Props share, by source.
using System;
using System.Collections.Generic;

namespace VrProps.Unity
{
    /// <summary>
    /// The shared cameras of the scene, one per source (<see cref="TrackerSource.DeviceKey"/>:
    /// the same serial, file or synthetic seed), counted by the components using them. A
    /// component <see cref="Reserve"/>s its camera on the main thread when it is enabled, its
    /// worker <see cref="Acquire"/>s it (the first opens it: slow for a RealSense, so never on the
    /// main thread) and calls <see cref="OpenDone"/>; trackers on a camera start once no open on
    /// it is pending (<see cref="PendingOpens"/>), so a synthetic scene has every prop enabled in
    /// that frame. The last <see cref="Release"/> frees the camera (its trackers keep the native
    /// camera until they are freed). Thread-safe: the table's lock is held only for bookkeeping,
    /// a camera's own lock while it opens.
    /// </summary>
    public static class SharedCameras
    {
        sealed class Entry
        {
            internal readonly object Gate = new object();
            internal VrPropCamera Camera;
            internal int Users;
            internal int Pending;
        }

        static readonly Dictionary<string, Entry> open = new Dictionary<string, Entry>();

        /// <summary>Counts a user of the camera of <paramref name="key"/> with an open pending; pair with <see cref="OpenDone"/> and <see cref="Release"/>.</summary>
        public static void Reserve(string key)
        {
            if (key == null)
            {
                throw new ArgumentNullException("key");
            }
            lock (open)
            {
                Entry e;
                if (!open.TryGetValue(key, out e))
                {
                    e = new Entry();
                    open[key] = e;
                }
                e.Users++;
                e.Pending++;
            }
        }

        /// <summary>
        /// The camera of <paramref name="source"/> (reserved first), opened by the first caller;
        /// blocks while another caller opens it. Call from a worker.
        /// </summary>
        /// <exception cref="InvalidOperationException">not reserved.</exception>
        /// <exception cref="VrPropsException">the camera cannot be opened.</exception>
        public static VrPropCamera Acquire(TrackerSource source)
        {
            Entry e = Reserved(source, "Acquire");
            lock (e.Gate)
            {
                if (e.Camera == null || e.Camera.IsDisposed)
                {
                    e.Camera = VrPropCamera.Open(source);
                }
                return e.Camera;
            }
        }

        /// <summary>The entry of <paramref name="source"/>, which must be reserved (<paramref name="caller"/> names the call in the error).</summary>
        static Entry Reserved(TrackerSource source, string caller)
        {
            if (source == null)
            {
                throw new ArgumentNullException("source");
            }
            string key = source.DeviceKey();
            lock (open)
            {
                Entry e;
                if (!open.TryGetValue(key, out e))
                {
                    throw new InvalidOperationException("SharedCameras." + caller + " without Reserve for " + key);
                }
                return e;
            }
        }

        /// <summary>
        /// Replaces <paramref name="stale"/>, the camera of <paramref name="source"/>, by a newly
        /// opened one (unless another caller did already) and returns the new one; the stale
        /// handle is disposed (its trackers keep the native camera). For a synthetic scene that
        /// started before this caller joined. Call from a worker.
        /// </summary>
        public static VrPropCamera Renew(TrackerSource source, VrPropCamera stale)
        {
            Entry e = Reserved(source, "Renew");
            lock (e.Gate)
            {
                if (e.Camera == stale)
                {
                    e.Camera = VrPropCamera.Open(source);
                    if (stale != null)
                    {
                        stale.Dispose();
                    }
                }
                return e.Camera;
            }
        }

        /// <summary>One pending open of the camera of <paramref name="key"/> finished (well or not).</summary>
        public static void OpenDone(string key)
        {
            Entry e;
            lock (open)
            {
                if (key != null && open.TryGetValue(key, out e) && e.Pending > 0)
                {
                    e.Pending--;
                }
            }
        }

        /// <summary>Gives back one use of the camera of <paramref name="key"/>; the last frees it.</summary>
        public static void Release(string key)
        {
            VrPropCamera last = null;
            lock (open)
            {
                Entry e;
                if (key == null || !open.TryGetValue(key, out e))
                {
                    return;
                }
                if (--e.Users <= 0)
                {
                    open.Remove(key);
                    last = e.Camera;
                }
            }
            if (last != null)
            {
                last.Dispose();
            }
        }

        /// <summary>Components using the camera of <paramref name="key"/> (0: not open).</summary>
        public static int Users(string key)
        {
            lock (open)
            {
                Entry e;
                return key != null && open.TryGetValue(key, out e) ? e.Users : 0;
            }
        }

        /// <summary>Opens of the camera of <paramref name="key"/> still running.</summary>
        public static int PendingOpens(string key)
        {
            lock (open)
            {
                Entry e;
                return key != null && open.TryGetValue(key, out e) ? e.Pending : 0;
            }
        }
    }
}
