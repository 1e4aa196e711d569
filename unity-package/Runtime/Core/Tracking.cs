// vrprops C# layer: sources, tracked state, the tracker. No UnityEngine dependency.
using System;
using VrProps.Native;

namespace VrProps
{
    /// <summary>Which frames the tracker reads (the C API's <c>VrpSourceKind</c>, same numbers).</summary>
    public enum SourceKind
    {
        /// <summary>An Intel RealSense camera (by serial, or the first one).</summary>
        RealSense = 0,
        /// <summary>A RealSense recording (.bag, .db3).</summary>
        Recording = 1,
        /// <summary>A folder of PNG frames written by <c>vrprops record</c>.</summary>
        Images = 2,
        /// <summary>The prop rendered along a known trajectory (no camera needed; ground truth available).</summary>
        Synthetic = 3,
    }

    /// <summary>Where ONNX Runtime runs the network (the C API's <c>VrpExecutionProvider</c>, same numbers).</summary>
    public enum ExecutionProvider
    {
        /// <summary>ONNX Runtime's CPU provider.</summary>
        Cpu = 0,
        /// <summary>NVIDIA CUDA, device 0 (needs the onnxruntime-gpu library with CUDA and cuDNN).</summary>
        Cuda = 1,
        /// <summary>DirectML on Windows, any DirectX 12 GPU (needs the onnxruntime-directml library).</summary>
        DirectML = 2,
    }

    /// <summary>Tracking status of a frame (the C API's <c>VrpTrackStatus</c>).</summary>
    public enum TrackStatus
    {
        /// <summary>Measured in this frame.</summary>
        Tracking = 0,
        /// <summary>Not found in this frame; the state is extrapolated.</summary>
        Coasting = 1,
        /// <summary>Not found for a while, or never: the pose is not valid.</summary>
        Lost = 2,
        /// <summary>No new frame for 0.5 s (a stalled or unplugged camera): the last pose, not valid.</summary>
        Stale = 3,
    }

    /// <summary>The tracker's background threads (the C API's <c>VrpRunState</c>).</summary>
    public enum RunState
    {
        /// <summary>Not started, or stopped.</summary>
        Stopped = 0,
        /// <summary>Capturing and tracking.</summary>
        Running = 1,
        /// <summary>The source ended; the threads finished.</summary>
        Ended = 2,
        /// <summary>The camera is disconnected; capture retries.</summary>
        Disconnected = 3,
        /// <summary>An error stopped the threads (<see cref="VrPropTracker.ErrorMessage"/>).</summary>
        Failed = 4,
    }

    /// <summary>A 3-vector of floats (no UnityEngine dependency).</summary>
    [Serializable]
    public struct Float3
    {
        /// <summary>Components.</summary>
        public float X, Y, Z;

        /// <summary>A vector.</summary>
        public Float3(float x, float y, float z)
        {
            X = x;
            Y = y;
            Z = z;
        }

        /// <inheritdoc/>
        public override string ToString()
        {
            return "(" + X.ToString("R") + ", " + Y.ToString("R") + ", " + Z.ToString("R") + ")";
        }
    }

    /// <summary>A quaternion <c>[x, y, z, w]</c> of floats (no UnityEngine dependency).</summary>
    [Serializable]
    public struct Quat
    {
        /// <summary>Components; w is the scalar part.</summary>
        public float X, Y, Z, W;

        /// <summary>A quaternion.</summary>
        public Quat(float x, float y, float z, float w)
        {
            X = x;
            Y = y;
            Z = z;
            W = w;
        }

        /// <inheritdoc/>
        public override string ToString()
        {
            return "(" + X.ToString("R") + ", " + Y.ToString("R") + ", " + Z.ToString("R") + ", " + W.ToString("R") + ")";
        }
    }

    /// <summary>
    /// Conversions from the tracker's camera frame (OpenCV: x right, y down, z forward, right-handed;
    /// metres) to Unity's (x right, y up, z forward, left-handed): a flip of y.
    /// </summary>
    public static class CameraFrame
    {
        /// <summary>A camera-frame point in Unity's axes: <c>(x, -y, z)</c>.</summary>
        public static Float3 ToUnityPosition(Float3 p)
        {
            return new Float3(p.X, -p.Y, p.Z);
        }

        /// <summary>
        /// A camera-frame rotation in Unity's axes: <c>S R S</c> with <c>S = diag(1, -1, 1)</c>,
        /// which for a quaternion is <c>(-x, y, -z, w)</c> (an axis is a pseudovector).
        /// </summary>
        public static Quat ToUnityRotation(Quat q)
        {
            return new Quat(-q.X, q.Y, -q.Z, q.W);
        }
    }

    /// <summary>
    /// What to track from. Plain settings; <see cref="VrPropTracker.Open"/> copies them.
    /// </summary>
    public sealed class TrackerSource
    {
        /// <summary>The kind of source.</summary>
        public SourceKind Kind = SourceKind.Synthetic;
        /// <summary>The camera serial (null or empty: the first camera), the recording file or the image folder.</summary>
        public string Path;
        /// <summary>Synthetic: the seed of the trajectory and noise.</summary>
        public ulong Seed;
        /// <summary>Synthetic: frames before the end of the stream (0: endless).</summary>
        public ulong Frames;
        /// <summary>Frames per second: the synthetic source's rate, or the camera's (30 or 60).</summary>
        public float Fps = 30f;
        /// <summary>Synthetic: deliver frames at <see cref="Fps"/> as a camera does (false: as fast as rendered).</summary>
        public bool Realtime;
        /// <summary>Run the network on every n-th frame (1: every frame; the paper used 2).</summary>
        public uint Every = 1;
        /// <summary>ONNX Runtime intra-op threads (0: its default, all cores; 1, the default, is fastest for the compact network and leaves the other cores to the game).</summary>
        public uint Threads = 1;
        /// <summary>The depth fit on every tracked frame: null the prop's setting (on unless its build.toml said otherwise), true on, false off.</summary>
        public bool? DepthFit;
        /// <summary>Most depth points the fit uses a frame (its point budget); 0: the prop's setting (16 to 1000000 otherwise).</summary>
        public uint FitPoints;
        /// <summary>Where ONNX Runtime runs the network. One the loaded ONNX Runtime library lacks falls back to the CPU (see <see cref="VrPropTracker.ProviderNote"/>).</summary>
        public ExecutionProvider Provider = ExecutionProvider.Cpu;
        /// <summary>Divide the light's colour cast out of each frame before the prop's colours are looked for (true, the default: the prop's palette holds its colours under a white light); false trusts the camera's white balance.</summary>
        public bool WhiteBalance = true;

        /// <summary>Throws for settings no source accepts.</summary>
        /// <exception cref="ArgumentException">a recording or image source without a path; a path with a NUL.</exception>
        /// <exception cref="ArgumentOutOfRangeException">an unknown kind.</exception>
        internal void Check()
        {
            if ((Kind == SourceKind.Recording || Kind == SourceKind.Images) && string.IsNullOrEmpty(Path))
            {
                throw new ArgumentException("a " + Kind + " source needs a path", "source");
            }
            if (!Enum.IsDefined(typeof(SourceKind), Kind))
            {
                throw new ArgumentOutOfRangeException("source", "unknown source kind " + (int)Kind);
            }
            if (Path != null && Path.IndexOf('\0') >= 0)
            {
                throw new ArgumentException("the source path contains a NUL character", "source");
            }
        }

        /// <summary>The native descriptor of these settings, its <c>path</c> left NULL (the caller pins it).</summary>
        internal unsafe VrpSourceDesc Describe()
        {
            VrPropsLibrary.EnsureLoaded();
            VrpSourceDesc desc;
            Interop.Check(NativeMethods.vrp_source_desc_default(&desc), "vrp_source_desc_default");
            desc.kind = (int)Kind;
            desc.seed = Seed;
            desc.frames = Frames;
            desc.fps = Fps;
            desc.realtime = Realtime ? 1 : 0;
            desc.every = Every;
            desc.threads = Threads;
            desc.depth_fit = DepthFit.HasValue ? (DepthFit.Value ? 1 : 0) : -1;
            desc.fit_points = FitPoints;
            desc.execution_provider = (int)Provider;
            desc.white_balance = WhiteBalance ? 1 : 0;
            return desc;
        }

        /// <summary>A copy of these settings.</summary>
        public TrackerSource Copy()
        {
            return (TrackerSource)MemberwiseClone();
        }

        /// <summary>
        /// A key naming the device these settings open (kind, path or serial, seed, rate), so
        /// that trackers asking for the same camera share it.
        /// </summary>
        public string DeviceKey()
        {
            return (int)Kind + "|" + (Path ?? "") + "|" + Seed + "|" + Frames + "|" + Fps.ToString("R") + "|" + (Realtime ? 1 : 0);
        }

        /// <summary>A RealSense camera (serial null: the first one).</summary>
        public static TrackerSource Camera(string serial = null)
        {
            return new TrackerSource { Kind = SourceKind.RealSense, Path = serial };
        }

        /// <summary>A RealSense recording.</summary>
        public static TrackerSource Recording(string file)
        {
            return new TrackerSource { Kind = SourceKind.Recording, Path = file };
        }

        /// <summary>A folder of PNG frames.</summary>
        public static TrackerSource Images(string folder)
        {
            return new TrackerSource { Kind = SourceKind.Images, Path = folder };
        }

        /// <summary>The synthetic source (frames 0: endless).</summary>
        public static TrackerSource Synthetic(ulong seed, ulong frames = 0, bool realtime = false)
        {
            return new TrackerSource { Kind = SourceKind.Synthetic, Seed = seed, Frames = frames, Realtime = realtime };
        }
    }

    /// <summary>
    /// One published tracking state, in the camera frame. Reused: <see cref="VrPropTracker.TryGetLatest"/>
    /// fills it in place, so reading every frame allocates nothing. Not thread-safe (one reader each).
    /// </summary>
    public sealed class TrackState
    {
        /// <summary>Object centroid in the camera frame (OpenCV axes), metres.</summary>
        public Float3 Position;
        /// <summary>Object-to-camera rotation (OpenCV axes), unit quaternion.</summary>
        public Quat Rotation;
        /// <summary>True when the pose is valid (tracking, or briefly coasting).</summary>
        public bool Valid;
        /// <summary>Blend weights in [0, 1], in <see cref="VrProp.BlendshapeNames"/> order (Unity takes 100 * w).</summary>
        public readonly float[] Weights;
        /// <summary>The source's frame number.</summary>
        public ulong Frame;
        /// <summary>The source's timestamp, seconds.</summary>
        public double TimestampSeconds;
        /// <summary>Tracking status.</summary>
        public TrackStatus Status;
        /// <summary>The background threads' state when this was read.</summary>
        public RunState RunState;
        /// <summary>True when the network ran on this frame.</summary>
        public bool Predicted;
        /// <summary>False when the object touches the frame border.</summary>
        public bool InView;
        /// <summary>True when depth gave the position.</summary>
        public bool HasDepth;
        /// <summary>Object pixels found.</summary>
        public uint MaskPixels;
        /// <summary>The network's time on this frame, ms.</summary>
        public float InferenceMs;
        /// <summary>The depth fit's time on this frame, ms (0 with the fit off).</summary>
        public float FitMs;
        /// <summary>From the frame's arrival (the capture call's return) to the published state, ms.</summary>
        public float TotalMs;
        /// <summary>Of which waiting for the inference thread, ms.</summary>
        public float QueueMs;
        /// <summary>When the frame arrived, nanoseconds on the library's clock (<see cref="VrPropTracker.ClockNowNs"/>).</summary>
        public ulong ArrivalNs;
        /// <summary>Frames dropped by capture so far.</summary>
        public ulong Dropped;
        /// <summary>Frames processed so far.</summary>
        public ulong Processed;

        /// <summary>Seconds since the state was published, as of the read.</summary>
        public double AgeSeconds;

        /// <summary>A state for a prop with <paramref name="weightCount"/> blend weights.</summary>
        public TrackState(int weightCount)
        {
            if (weightCount < 0)
            {
                throw new ArgumentOutOfRangeException("weightCount", "must be >= 0");
            }
            Weights = new float[weightCount];
            Rotation.W = 1f;
        }

        internal unsafe void SetPose(ref VrpPose pose)
        {
            fixed (VrpPose* p = &pose)
            {
                Position = new Float3(p->position[0], p->position[1], p->position[2]);
                Rotation = new Quat(p->rotation[0], p->rotation[1], p->rotation[2], p->rotation[3]);
                Valid = p->valid != 0;
            }
        }

        internal void SetInfo(ref VrpFrameInfo info)
        {
            Frame = info.frame;
            TimestampSeconds = info.timestamp_s;
            Status = (TrackStatus)info.status;
            RunState = (RunState)info.run_state;
            Predicted = info.predicted != 0;
            InView = info.in_view != 0;
            HasDepth = info.has_depth != 0;
            MaskPixels = info.mask_pixels;
            InferenceMs = info.inference_ms;
            FitMs = info.fit_ms;
            TotalMs = info.total_ms;
            QueueMs = info.queue_ms;
            ArrivalNs = info.arrival_ns;
            Dropped = info.dropped;
            Processed = info.processed;
            AgeSeconds = info.age_s;
        }
    }

    /// <summary>
    /// Tracks one prop on one source: capture and inference on native background threads
    /// (<see cref="Start"/>), or one frame at a time on the caller's thread (<see cref="Step"/>).
    /// Thread rules: <see cref="TryGetLatest"/>, <see cref="RunState"/> and <see cref="ErrorMessage"/>
    /// may be called from any thread at any time (they never wait for inference); Start, Stop,
    /// Step and Dispose from one thread at a time. Keeps its <see cref="Prop"/> alive.
    /// </summary>
    public sealed class VrPropTracker : IDisposable
    {
        readonly TrackerHandle handle;

        /// <summary>The prop tracked (kept alive by this tracker).</summary>
        public VrProp Prop { get; private set; }

        VrPropTracker(TrackerHandle handle, VrProp prop)
        {
            this.handle = handle;
            Prop = prop;
        }

        /// <summary>
        /// Opens a tracker (stopped) of <paramref name="prop"/> on <paramref name="source"/>: opens
        /// the camera or file and loads the network through ONNX Runtime.
        /// </summary>
        /// <exception cref="ArgumentNullException">prop or source is null.</exception>
        /// <exception cref="ArgumentException">a non-synthetic source without a path (camera excepted).</exception>
        /// <exception cref="ObjectDisposedException">prop is disposed.</exception>
        /// <exception cref="VrPropsException">the source cannot be opened, or ONNX Runtime is missing.</exception>
        public static unsafe VrPropTracker Open(VrProp prop, TrackerSource source)
        {
            if (prop == null)
            {
                throw new ArgumentNullException("prop");
            }
            if (source == null)
            {
                throw new ArgumentNullException("source");
            }
            source.Check();
            if (prop.IsDisposed)
            {
                throw new ObjectDisposedException("VrProp");
            }
            VrpSourceDesc desc = source.Describe();
            byte[] path = string.IsNullOrEmpty(source.Path) ? null : Interop.Utf8Z(source.Path);
            TrackerHandle handle = new TrackerHandle();
            bool added = false;
            try
            {
                prop.Handle.DangerousAddRef(ref added);
                VrpTracker* raw = null;
                VrpStatus status;
                fixed (byte* pp = path)
                {
                    desc.path = pp;
                    status = NativeMethods.vrp_tracker_open((VrpProp*)prop.Handle.DangerousGetHandle(), &desc, &raw);
                }
                if (status != VrpStatus.Ok)
                {
                    throw Interop.Failure(status, "opening a " + source.Kind + " tracker of " + prop.Name);
                }
                handle.Adopt((IntPtr)raw, prop.Handle);
            }
            catch
            {
                handle.Dispose();
                throw;
            }
            finally
            {
                if (added)
                {
                    prop.Handle.DangerousRelease();
                }
            }
            return new VrPropTracker(handle, prop);
        }

        /// <summary>
        /// Opens a tracker (stopped) of <paramref name="prop"/> on the shared
        /// <paramref name="camera"/>; start it with <see cref="Start"/> (<see cref="Step"/> is for
        /// trackers with a source of their own). On a synthetic camera the prop joins its scene:
        /// open every tracker before starting any.
        /// </summary>
        /// <exception cref="ArgumentNullException">prop or camera is null.</exception>
        /// <exception cref="ObjectDisposedException">prop or camera is disposed.</exception>
        /// <exception cref="VrPropsException"><see cref="VrPropsStatus.WrongState"/> when a synthetic scene already started; ONNX Runtime errors.</exception>
        public static unsafe VrPropTracker OpenOnCamera(VrProp prop, VrPropCamera camera)
        {
            if (prop == null)
            {
                throw new ArgumentNullException("prop");
            }
            if (camera == null)
            {
                throw new ArgumentNullException("camera");
            }
            if (prop.IsDisposed)
            {
                throw new ObjectDisposedException("VrProp");
            }
            TrackerHandle handle = new TrackerHandle();
            bool propAdded = false;
            bool cameraAdded = false;
            try
            {
                prop.Handle.DangerousAddRef(ref propAdded);
                camera.Handle.DangerousAddRef(ref cameraAdded);
                VrpTracker* raw = null;
                VrpStatus status = NativeMethods.vrp_tracker_open_on_camera(
                    (VrpProp*)prop.Handle.DangerousGetHandle(),
                    (VrpCamera*)camera.Handle.DangerousGetHandle(),
                    &raw);
                if (status != VrpStatus.Ok)
                {
                    throw Interop.Failure(status, "opening a tracker of " + prop.Name + " on a shared camera");
                }
                handle.Adopt((IntPtr)raw, prop.Handle);
            }
            catch
            {
                handle.Dispose();
                throw;
            }
            finally
            {
                if (cameraAdded)
                {
                    camera.Handle.DangerousRelease();
                }
                if (propAdded)
                {
                    prop.Handle.DangerousRelease();
                }
            }
            return new VrPropTracker(handle, prop);
        }

        /// <summary>Takes a reference on the native handle for one call (ObjectDisposedException once disposed).</summary>
        unsafe VrpTracker* Acquire(out bool added)
        {
            added = false;
            handle.DangerousAddRef(ref added);
            return (VrpTracker*)handle.DangerousGetHandle();
        }

        void Release(bool added)
        {
            if (added)
            {
                handle.DangerousRelease();
            }
        }

        /// <summary>Starts capture and inference on background threads.</summary>
        /// <exception cref="VrPropsException"><see cref="VrPropsStatus.WrongState"/> when already running.</exception>
        public unsafe void Start()
        {
            bool added;
            VrpTracker* t = Acquire(out added);
            try
            {
                Interop.Check(NativeMethods.vrp_tracker_start(t), "starting the tracker");
            }
            finally
            {
                Release(added);
            }
        }

        /// <summary>Stops the background threads (waits for the frame in progress); a no-op when stopped.</summary>
        public unsafe void Stop()
        {
            bool added;
            VrpTracker* t = Acquire(out added);
            try
            {
                Interop.Check(NativeMethods.vrp_tracker_stop(t), "stopping the tracker");
            }
            finally
            {
                Release(added);
            }
        }

        /// <summary>
        /// Processes one frame on the calling thread (the tracker must be stopped). Returns false
        /// when the source has no more frames.
        /// </summary>
        /// <exception cref="VrPropsException"><see cref="VrPropsStatus.WrongState"/> while running; capture errors.</exception>
        public unsafe bool Step()
        {
            bool added;
            VrpTracker* t = Acquire(out added);
            try
            {
                VrpStatus s = NativeMethods.vrp_tracker_step(t);
                if (s == VrpStatus.EndOfStream)
                {
                    return false;
                }
                Interop.Check(s, "stepping the tracker");
                return true;
            }
            finally
            {
                Release(added);
            }
        }

        /// <summary>A state sized for this prop's weights.</summary>
        public TrackState CreateState()
        {
            return new TrackState(Prop.BlendshapeCount);
        }

        /// <summary>
        /// Copies the latest published state into <paramref name="state"/> without waiting.
        /// Returns false (state unchanged) before the first frame.
        /// </summary>
        /// <exception cref="ArgumentNullException">state is null.</exception>
        /// <exception cref="ArgumentException">state's weight array is shorter than the prop's weights.</exception>
        public bool TryGetLatest(TrackState state)
        {
            return TryGetLatest(state, null);
        }

        /// <summary>
        /// As <see cref="TryGetLatest(TrackState)"/>, with the pose extrapolated by the filters to
        /// <paramref name="timeNs"/> on the library's clock (<see cref="ClockNowNs"/>; pass the
        /// predicted display time): at most 0.1 s from the frame, beyond which the pose is the
        /// frame's, not valid, status <see cref="TrackStatus.Stale"/>.
        /// </summary>
        public bool TryGetAt(ulong timeNs, TrackState state)
        {
            return TryGetLatest(state, timeNs);
        }

        /// <summary>Now on the library's monotonic clock, nanoseconds.</summary>
        public static ulong ClockNowNs()
        {
            VrPropsLibrary.EnsureLoaded();
            return NativeMethods.vrp_clock_now_ns();
        }

        unsafe bool TryGetLatest(TrackState state, ulong? timeNs)
        {
            CheckState(state);
            VrpPose pose;
            VrpFrameInfo info;
            UIntPtr count = UIntPtr.Zero;
            VrpStatus s;
            bool added;
            VrpTracker* t = Acquire(out added);
            try
            {
                fixed (float* w = state.Weights)
                {
                    s = timeNs.HasValue
                        ? NativeMethods.vrp_tracker_latest_at(t, timeNs.Value, &pose, w, (UIntPtr)(ulong)state.Weights.Length, &count, &info)
                        : NativeMethods.vrp_tracker_latest(t, &pose, w, (UIntPtr)(ulong)state.Weights.Length, &count, &info);
                }
                if (s == VrpStatus.NoFrame)
                {
                    return false;
                }
                Interop.Check(s, "reading the latest state");
            }
            finally
            {
                Release(added);
            }
            state.SetPose(ref pose);
            state.SetInfo(ref info);
            return true;
        }

        /// <summary>
        /// The true pose and weights of frame <paramref name="frame"/> of a synthetic source, into
        /// <paramref name="state"/> (pose, weights and frame only). False for other sources.
        /// </summary>
        public unsafe bool TryGetGroundTruth(ulong frame, TrackState state)
        {
            CheckState(state);
            VrpPose pose;
            UIntPtr count = UIntPtr.Zero;
            VrpStatus s;
            bool added;
            VrpTracker* t = Acquire(out added);
            try
            {
                fixed (float* w = state.Weights)
                {
                    s = NativeMethods.vrp_tracker_ground_truth(t, frame, &pose, w, (UIntPtr)(ulong)state.Weights.Length, &count);
                }
                if (s == VrpStatus.NotAvailable)
                {
                    return false;
                }
                Interop.Check(s, "reading the ground truth of frame " + frame);
            }
            finally
            {
                Release(added);
            }
            state.SetPose(ref pose);
            state.Frame = frame;
            return true;
        }

        void CheckState(TrackState state)
        {
            if (state == null)
            {
                throw new ArgumentNullException("state");
            }
            if (state.Weights.Length < Prop.BlendshapeCount)
            {
                throw new ArgumentException("the state holds " + state.Weights.Length + " weights but the prop has "
                    + Prop.BlendshapeCount + ": make it with CreateState()", "state");
            }
        }

        /// <summary>The background threads' state.</summary>
        public unsafe RunState RunState
        {
            get
            {
                bool added;
                VrpTracker* t = Acquire(out added);
                try
                {
                    return (RunState)NativeMethods.vrp_tracker_run_state(t);
                }
                finally
                {
                    Release(added);
                }
            }
        }

        /// <summary>Where the network runs: the provider asked for, or <see cref="ExecutionProvider.Cpu"/> after a fallback.</summary>
        public unsafe ExecutionProvider ExecutionProvider
        {
            get
            {
                bool added;
                VrpTracker* t = Acquire(out added);
                try
                {
                    int used;
                    Interop.Check(NativeMethods.vrp_tracker_execution_provider(t, &used), "vrp_tracker_execution_provider");
                    return (ExecutionProvider)used;
                }
                finally
                {
                    Release(added);
                }
            }
        }

        /// <summary>Why the network does not run on the provider asked for (empty if it does).</summary>
        public unsafe string ProviderNote
        {
            get { return CopyString((t, b, l, o) => NativeMethods.vrp_tracker_provider_note(t, b, l, o), "reading the tracker's provider note"); }
        }

        /// <summary>The error that stopped the background threads (empty if none).</summary>
        public unsafe string ErrorMessage
        {
            get { return CopyString((t, b, l, o) => NativeMethods.vrp_tracker_error_message(t, b, l, o), "reading the tracker's error"); }
        }

        unsafe delegate VrpStatus TrackerStringCall(VrpTracker* tracker, byte* buf, UIntPtr len, UIntPtr* outLen);

        /// <summary>One of the tracker's strings, the handle held for the call.</summary>
        unsafe string CopyString(TrackerStringCall call, string what)
        {
            bool added;
            VrpTracker* t = Acquire(out added);
            try
            {
                IntPtr raw = (IntPtr)t;
                VrpStatus s;
                string m = Interop.CopyString((b, l, o) => call((VrpTracker*)raw, b, l, o), out s);
                Interop.Check(s, what);
                return m;
            }
            finally
            {
                Release(added);
            }
        }

        volatile bool disposed;

        /// <summary>True once disposed.</summary>
        public bool IsDisposed
        {
            get { return disposed; }
        }

        /// <summary>Stops the threads and frees the native tracker (then releases the prop).</summary>
        public void Dispose()
        {
            disposed = true;
            handle.Dispose();
        }
    }
}
