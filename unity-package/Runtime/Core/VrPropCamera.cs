// vrprops C# layer: one camera shared by several trackers. No UnityEngine dependency.
using System;
using VrProps.Native;

namespace VrProps
{
    /// <summary>
    /// A camera that several trackers share (<see cref="VrPropTracker.OpenOnCamera"/>): one native
    /// capture thread feeds every tracker started on it, each with its own inference, so two props
    /// (one in each hand) need one RealSense. The source's tracking settings (Every, DepthFit,
    /// FitPoints, Threads) apply to every tracker opened on it. A synthetic camera renders the
    /// props of its trackers in one scene, made when the first of them starts: open them all
    /// first. Thread rules: any thread; trackers keep the native camera open, so Dispose may come
    /// before theirs.
    /// </summary>
    public sealed class VrPropCamera : IDisposable
    {
        readonly CameraHandle handle;

        /// <summary>What it was opened with (a copy).</summary>
        public TrackerSource Source { get; private set; }

        VrPropCamera(CameraHandle handle, TrackerSource source)
        {
            this.handle = handle;
            Source = source;
        }

        internal CameraHandle Handle
        {
            get { return handle; }
        }

        /// <summary>Opens the camera of <paramref name="source"/> (a synthetic one waits for its props).</summary>
        /// <exception cref="ArgumentNullException">source is null.</exception>
        /// <exception cref="ArgumentException">a recording or image source without a path.</exception>
        /// <exception cref="VrPropsException">the device or file cannot be opened.</exception>
        public static unsafe VrPropCamera Open(TrackerSource source)
        {
            if (source == null)
            {
                throw new ArgumentNullException("source");
            }
            source.Check();
            VrpSourceDesc desc = source.Describe();
            byte[] path = string.IsNullOrEmpty(source.Path) ? null : Interop.Utf8Z(source.Path);
            CameraHandle handle = new CameraHandle();
            try
            {
                VrpCamera* raw = null;
                VrpStatus status;
                fixed (byte* pp = path)
                {
                    desc.path = pp;
                    status = NativeMethods.vrp_camera_open(&desc, &raw);
                }
                if (status != VrpStatus.Ok)
                {
                    throw Interop.Failure(status, "opening a shared " + source.Kind + " camera");
                }
                handle.Adopt((IntPtr)raw);
            }
            catch
            {
                handle.Dispose();
                throw;
            }
            return new VrPropCamera(handle, source.Copy());
        }

        /// <summary>True once disposed.</summary>
        public bool IsDisposed
        {
            get { return handle.IsClosed; }
        }

        /// <summary>Releases this handle; trackers opened on the camera keep it open until they are disposed.</summary>
        public void Dispose()
        {
            handle.Dispose();
        }
    }
}
