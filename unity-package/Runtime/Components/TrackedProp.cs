// vrprops Unity component: drives a Transform and a SkinnedMeshRenderer from the native tracker.
using System;
using System.IO;
using UnityEngine;
using UnityEngine.Events;

namespace VrProps.Unity
{
    /// <summary>
    /// Tracks a real object and applies its pose and shape to a GameObject each frame.
    /// <para>
    /// On enable it loads the prop (a <c>NAME.vrprop</c> folder, relative to StreamingAssets or
    /// absolute) and opens its tracker on a worker task (the main thread never waits: a VR
    /// compositor would drop frames), on the camera it shares with every other Tracked Prop of
    /// the same source (<see cref="shareCamera"/>: one capture thread, one RealSense for a prop in
    /// each hand), or on a source of its own. The first <c>Update</c> starts it, so that every
    /// component enabled in one frame has joined the camera first. Each <c>Update</c> then reads
    /// the state at the predicted display time (<see cref="DisplayTime"/>) without blocking,
    /// converts it from the camera frame (OpenCV axes) to Unity's (<see cref="CameraFrame"/>),
    /// places <see cref="target"/> relative to <see cref="cameraTransform"/>, and sets every
    /// blendshape whose name matches one of the prop's (<c>pc1+</c>, <c>pc1-</c>, ...) to
    /// <c>100 * w</c>. With no renderer below <see cref="target"/> it builds one from the prop
    /// (<see cref="PropObject"/>; <see cref="createRendererIfMissing"/>). On disable it hands the
    /// tracker to a background task that stops and frees it, and returns at once. Errors
    /// (loading, opening, a run that fails, before or after its first frame) are kept in
    /// <see cref="LastError"/>, logged and raised as <see cref="onError"/>; <see cref="Phase"/>
    /// says where it is.
    /// </para>
    /// Main-thread only, as every MonoBehaviour; the native threads never call back into Unity.
    /// Named apart from <see cref="VrProps.VrPropTracker"/>, the native tracker it drives, so that
    /// both can be used in one file without an alias.
    /// </summary>
    [AddComponentMenu("VR Props/Tracked Prop")]
    public sealed class TrackedProp : MonoBehaviour
    {
        /// <summary>Where frames come from.</summary>
        public enum Source
        {
            /// <summary>An Intel RealSense camera (serial in sourcePath, or empty for the first).</summary>
            Camera,
            /// <summary>A RealSense recording (.bag/.db3) at sourcePath.</summary>
            Recording,
            /// <summary>The prop rendered along a known trajectory: no camera needed.</summary>
            Synthetic,
            /// <summary>A folder of PNG frames (vrprops record) at sourcePath.</summary>
            Images,
        }

        [Tooltip("The prop folder (NAME.vrprop), relative to StreamingAssets or absolute.")]
        public string propPath = "prop.vrprop";

        [Tooltip("Where frames come from.")]
        public Source source = Source.Camera;

        [Tooltip("Camera: serial (empty: the first camera). Recording: the .bag/.db3 file. Images: the folder. Relative paths are under StreamingAssets.")]
        public string sourcePath = "";

        [Tooltip("Synthetic source: the seed of its trajectory.")]
        public int syntheticSeed = 1;

        [Tooltip("Run the network on every n-th frame and interpolate between (the paper used 2).")]
        [Range(1, 8)]
        public int predictEvery = 2;

        [Tooltip("Refine every frame's pose and shape by fitting the prop's shape model to the depth (about 2 ms a frame on one core). Off: the network and the depth median alone.")]
        public bool depthFit = true;

        [Tooltip("Most depth points the fit uses a frame (its point budget); 0: the prop's setting.")]
        [Range(0, 50000)]
        public int fitPoints = 0;

        [Tooltip("Divide the light's colour cast out of each frame before the prop's colours are looked for (the prop's palette holds its colours under a white light; a warm or cool room light moves them). Off: trust the camera's white balance.")]
        public bool whiteBalance = true;

        [Tooltip("Where ONNX Runtime runs the network: CPU, CUDA (the onnxruntime-gpu library) or DirectML (Windows, onnxruntime-directml). One the packaged ONNX Runtime lacks falls back to the CPU with a warning in the console.")]
        public ExecutionProvider executionProvider = ExecutionProvider.Cpu;

        [Tooltip("Share one camera (one capture thread) with every other Tracked Prop of the same source: the same serial, file or synthetic seed. The first one's tracking settings apply to all.")]
        public bool shareCamera = true;

        [Tooltip("Show the pose at the predicted display time (XR display active: the display's next frames; else this frame's time), extrapolated by the tracker's filters, instead of the latest camera frame's.")]
        public bool poseAtDisplayTime = true;

        [Tooltip("With no SkinnedMeshRenderer below the target, build the prop's mesh, blendshapes and texture from its folder (no glTF importer needed).")]
        public bool createRendererIfMissing = true;

        [Tooltip("The RealSense camera's place in the scene; poses are relative to it. Empty: world origin. A Camera Calibration sets it.")]
        public Transform cameraTransform;

        [Tooltip("The object to move. Empty: this GameObject.")]
        public Transform target;

        [Tooltip("The prop's mesh (imported model.glb). Empty: the first SkinnedMeshRenderer below target.")]
        public SkinnedMeshRenderer skinnedMeshRenderer;

        [Tooltip("The mesh was imported from glTF (glTFast, UnityGLTF) or FBX, which negate x: compensate with a half turn about the mesh's z.")]
        public bool meshImportedFromGltf = true;

        [Tooltip("Extra smoothing of the position (0: none, 0.9: heavy), per 1/60 s.")]
        [Range(0f, 0.99f)]
        public float positionSmoothing;

        [Tooltip("Extra smoothing of the rotation (0: none, 0.9: heavy), per 1/60 s.")]
        [Range(0f, 0.99f)]
        public float rotationSmoothing;

        [Tooltip("Extra smoothing of the blend weights (0: none, 0.9: heavy), per 1/60 s.")]
        [Range(0f, 0.99f)]
        public float weightSmoothing;

        [Tooltip("Hide the renderer while tracking is lost.")]
        public bool hideWhenLost = true;

        [Tooltip("Raised when tracking is lost.")]
        public UnityEvent onTrackingLost = new UnityEvent();

        [Tooltip("Raised when the object is found (again).")]
        public UnityEvent onTrackingFound = new UnityEvent();

        /// <summary>An error message event (serialisable in the inspector).</summary>
        [Serializable]
        public sealed class ErrorEvent : UnityEvent<string>
        {
        }

        [Tooltip("Raised with the message when loading, opening or tracking fails.")]
        public ErrorEvent onError = new ErrorEvent();

        global::VrProps.VrProp prop;
        global::VrProps.VrPropTracker tracker;
        string cameraKey;
        bool startPending;
        System.Threading.Tasks.Task<Opened> opening;

        /// <summary>Where the component is in its life.</summary>
        public enum OpenPhase
        {
            /// <summary>Disabled, or not started.</summary>
            Idle,
            /// <summary>The prop, network and camera are loading on a worker.</summary>
            Opening,
            /// <summary>Opened; the tracker starts once every prop on its camera has opened.</summary>
            Starting,
            /// <summary>Tracking on the native threads.</summary>
            Running,
            /// <summary>Opening or tracking failed: <see cref="LastError"/>; enable again to retry.</summary>
            Failed,
        }

        /// <summary>Where the component is now (shown in the inspector's status).</summary>
        public OpenPhase Phase { get; private set; }
        TrackState state;
        int[] blendshapeIndex = new int[0];
        float[] appliedWeights = new float[0];
        bool tracking;
        bool hasPose;

        /// <summary>True while the object is tracked (or briefly coasting).</summary>
        public bool IsTracking
        {
            get { return tracking; }
        }

        /// <summary>The latest state read (camera frame), or null before the first.</summary>
        public TrackState State
        {
            get { return hasPose ? state : null; }
        }

        /// <summary>The weights applied last, in prop order, in [0, 1].</summary>
        public float[] AppliedWeights
        {
            get { return appliedWeights; }
        }

        /// <summary>The last error (loading, opening, or the native threads'), or empty.</summary>
        public string LastError { get; private set; }

        /// <summary>The loaded prop, or null.</summary>
        public global::VrProps.VrProp Prop
        {
            get { return prop; }
        }

        void OnEnable()
        {
            Begin();
        }

        void OnDisable()
        {
            End();
        }

        void Update()
        {
            Poll(Time.deltaTime);
        }

        /// <summary>Resolves a path relative to StreamingAssets.</summary>
        public static string ResolvePath(string path)
        {
            if (string.IsNullOrEmpty(path) || Path.IsPathRooted(path))
            {
                return path;
            }
            return Path.Combine(Application.streamingAssetsPath, path);
        }

        /// <summary>
        /// Starts opening (OnEnable calls it): the prop, its network (ONNX Runtime) and the camera
        /// load on a worker task, so the main thread never waits for them (<see cref="Phase"/>
        /// is <see cref="OpenPhase.Opening"/> meanwhile); <see cref="Poll"/> adopts the result and
        /// starts the tracker once every open pending on its shared camera is done. Returns at
        /// once.
        /// </summary>
        public void Begin()
        {
            End();
            LastError = string.Empty;
            TrackerSource src = SourceSettings();
            string key = shareCamera ? src.DeviceKey() : null;
            if (key != null)
            {
                SharedCameras.Reserve(key);
            }
            string path = ResolvePath(propPath);
            bool wantMesh = createRendererIfMissing && Renderer() == null;
            Phase = OpenPhase.Opening;
            opening = System.Threading.Tasks.Task.Run(() => Open(path, src, key, wantMesh));
        }

        /// <summary>The source settings of the fields.</summary>
        TrackerSource SourceSettings()
        {
            var src = new TrackerSource
            {
                Every = (uint)Math.Max(1, predictEvery),
                DepthFit = depthFit,
                FitPoints = fitPoints > 0 ? (uint)Math.Max(16, fitPoints) : 0u,
                Provider = executionProvider,
                WhiteBalance = whiteBalance,
            };
            switch (source)
            {
                case Source.Camera:
                    src.Kind = SourceKind.RealSense;
                    src.Path = sourcePath;
                    break;
                case Source.Recording:
                    src.Kind = SourceKind.Recording;
                    src.Path = ResolvePath(sourcePath);
                    break;
                case Source.Images:
                    src.Kind = SourceKind.Images;
                    src.Path = ResolvePath(sourcePath);
                    break;
                default:
                    src.Kind = SourceKind.Synthetic;
                    src.Seed = (ulong)Math.Max(0, syntheticSeed);
                    src.Realtime = true;
                    break;
            }
            return src;
        }

        /// <summary>What a worker opened, or why it could not.</summary>
        sealed class Opened
        {
            internal global::VrProps.VrProp Prop;
            internal global::VrProps.VrPropTracker Tracker;
            internal PropMesh Mesh;
            internal string CameraKey;
            internal string Error;

            /// <summary>Frees what was opened, off the main thread.</summary>
            internal void DisposeInBackground()
            {
                global::VrProps.VrPropTracker t = Tracker;
                global::VrProps.VrProp p = Prop;
                string key = CameraKey;
                Tracker = null;
                Prop = null;
                CameraKey = null;
                System.Threading.Tasks.Task.Run(() =>
                {
                    if (t != null)
                    {
                        t.Dispose();
                    }
                    if (p != null)
                    {
                        p.Dispose();
                    }
                    SharedCameras.Release(key);
                });
            }
        }

        /// <summary>The worker's part of <see cref="Begin"/>: never throws (the error is kept).</summary>
        static Opened Open(string path, TrackerSource src, string key, bool wantMesh)
        {
            var o = new Opened { CameraKey = key };
            try
            {
                o.Prop = global::VrProps.VrProp.Load(path);
                o.Tracker = key != null
                    ? OpenShared(o.Prop, src)
                    : global::VrProps.VrPropTracker.Open(o.Prop, src);
                if (wantMesh)
                {
                    o.Mesh = PropMesh.Read(o.Prop);
                }
            }
            catch (Exception e)
            {
                o.Error = e.Message;
            }
            finally
            {
                SharedCameras.OpenDone(key);
            }
            return o;
        }

        /// <summary>
        /// A tracker on the shared camera of <paramref name="src"/>. A synthetic camera whose scene
        /// already started (this component enabled again while others run on it) takes no new
        /// prop: this one gets a fresh scene of its own.
        /// </summary>
        static global::VrProps.VrPropTracker OpenShared(global::VrProps.VrProp prop, TrackerSource src)
        {
            VrPropCamera camera = SharedCameras.Acquire(src);
            try
            {
                return global::VrProps.VrPropTracker.OpenOnCamera(prop, camera);
            }
            catch (ObjectDisposedException)
            {
                // Another component renewed the camera meanwhile: take the new one.
                return global::VrProps.VrPropTracker.OpenOnCamera(prop, SharedCameras.Acquire(src));
            }
            catch (VrPropsException e)
            {
                if (src.Kind != SourceKind.Synthetic || e.Status != VrPropsStatus.WrongState)
                {
                    throw;
                }
                return global::VrProps.VrPropTracker.OpenOnCamera(prop, SharedCameras.Renew(src, camera));
            }
        }

        /// <summary>Takes what the worker opened: the tracker, the renderer (built on this thread), the names.</summary>
        void Adopt(Opened o)
        {
            if (o.Error != null)
            {
                o.DisposeInBackground();
                Fail(o.Error);
                return;
            }
            prop = o.Prop;
            tracker = o.Tracker;
            cameraKey = o.CameraKey;
            try
            {
                string providerNote = tracker.ProviderNote;
                if (providerNote.Length > 0)
                {
                    Debug.LogWarning("VR Props: " + providerNote, this);
                }
                state = tracker.CreateState();
                if (o.Mesh != null && Renderer() == null)
                {
                    CreateRenderer(o.Mesh);
                }
                BindBlendshapes();
            }
            catch (Exception e)
            {
                // A renderer that cannot be built (no lit shader in a player) is an error shown, not a stuck component.
                End();
                Fail(e.Message);
                return;
            }
            startPending = true;
            Phase = OpenPhase.Starting;
        }

        /// <summary>Keeps, logs and raises an error; the component stays failed until enabled again.</summary>
        void Fail(string message)
        {
            LastError = message;
            Phase = OpenPhase.Failed;
            Debug.LogError("VR Props: " + message, this);
            onError.Invoke(message);
        }

        /// <summary>A child with the prop's own mesh, texture and material (<see cref="PropObject"/>).</summary>
        void CreateRenderer(PropMesh m)
        {
            string[] names = new string[prop.BlendshapeCount];
            prop.BlendshapeNames.CopyTo(names, 0);
            var child = new GameObject(prop.Name + " mesh");
            // At the target's origin in its frame (not keeping a world position).
            child.transform.SetParent(target != null ? target : transform, false);
            var smr = child.AddComponent<SkinnedMeshRenderer>();
            smr.sharedMesh = PropObject.BuildMesh(m, names, prop.Name);
            smr.sharedMaterial = PropObject.BuildMaterial(PropObject.BuildTexture(m, prop.Name), null, prop.Name);
            skinnedMeshRenderer = smr;
            meshImportedFromGltf = false;
        }

        /// <summary>Maps the prop's weight names to the renderer's blendshape indices.</summary>
        void BindBlendshapes()
        {
            int missing = Bind(prop.BlendshapeNames);
            if (missing > 0)
            {
                Mesh mesh = Renderer() != null ? Renderer().sharedMesh : null;
                Debug.LogWarning("VR Props: " + missing + " of the prop's " + prop.BlendshapeCount + " blendshapes ("
                    + string.Join(", ", prop.BlendshapeNames) + ") are not on "
                    + (mesh != null ? "mesh " + mesh.name : "any SkinnedMeshRenderer")
                    + ": import the prop's model.glb (glTFast keeps the names) or name your mesh's blendshapes the same", this);
            }
        }

        /// <summary>Binds names to blendshape indices; returns how many are missing.</summary>
        int Bind(System.Collections.Generic.IList<string> names)
        {
            blendshapeIndex = new int[names.Count];
            appliedWeights = new float[names.Count];
            SkinnedMeshRenderer smr = Renderer();
            Mesh mesh = smr != null ? smr.sharedMesh : null;
            int missing = 0;
            for (int i = 0; i < names.Count; i++)
            {
                blendshapeIndex[i] = mesh != null ? mesh.GetBlendShapeIndex(names[i]) : -1;
                if (blendshapeIndex[i] < 0)
                {
                    missing++;
                }
            }
            hasApplied = false;
            return missing;
        }

        SkinnedMeshRenderer Renderer()
        {
            if (skinnedMeshRenderer == null)
            {
                Transform t = target != null ? target : transform;
                skinnedMeshRenderer = t.GetComponentInChildren<SkinnedMeshRenderer>();
            }
            return skinnedMeshRenderer;
        }

        /// <summary>
        /// Stops tracking (OnDisable calls it) and returns at once: the tracker, the prop and the
        /// camera are freed by a background task (stopping joins native threads: up to 2 s when a
        /// camera hangs), and an open still running is freed when it completes. A renderer hidden
        /// while lost is shown again.
        /// </summary>
        public void End()
        {
            if (opening != null)
            {
                System.Threading.Tasks.Task<Opened> pending = opening;
                opening = null;
                pending.ContinueWith(done => done.Result.DisposeInBackground());
            }
            if (tracker != null || prop != null || cameraKey != null)
            {
                new Opened { Tracker = tracker, Prop = prop, CameraKey = cameraKey }.DisposeInBackground();
            }
            tracker = null;
            prop = null;
            cameraKey = null;
            startPending = false;
            hasPose = false;
            hasApplied = false;
            if (hideWhenLost && skinnedMeshRenderer != null)
            {
                skinnedMeshRenderer.enabled = true;
            }
            tracking = false;
            if (Phase != OpenPhase.Failed)
            {
                Phase = OpenPhase.Idle;
            }
        }

        /// <summary>Reads the latest state (never blocks) and applies it; Update calls it.</summary>
        public void Poll(float deltaTime)
        {
            if (opening != null)
            {
                if (!opening.IsCompleted)
                {
                    return;
                }
                Opened o = opening.Result;
                opening = null;
                Adopt(o);
            }
            if (tracker == null)
            {
                return;
            }
            if (startPending)
            {
                // Every component enabled with this one has joined the shared camera first.
                if (cameraKey != null && SharedCameras.PendingOpens(cameraKey) > 0)
                {
                    return;
                }
                startPending = false;
                try
                {
                    tracker.Start();
                    Phase = OpenPhase.Running;
                }
                catch (Exception e)
                {
                    End();
                    Fail(e.Message);
                    return;
                }
            }
            // A run that failed before its first frame (a camera that cannot stream) is shown.
            if (tracker.RunState == RunState.Failed && Phase != OpenPhase.Failed)
            {
                string why = tracker.ErrorMessage;
                End();
                Fail("tracking stopped: " + why);
                return;
            }
            bool read = poseAtDisplayTime
                ? tracker.TryGetAt(DisplayTime.PredictedNs(), state)
                : tracker.TryGetLatest(state);
            if (!read)
            {
                return;
            }
            hasPose = true;
            Apply(state, deltaTime);
        }

        /// <summary>
        /// Applies one state (camera frame) to the target and the renderer: the pose converted to
        /// Unity's axes and placed relative to <see cref="cameraTransform"/>, the weights as
        /// <c>100 * w</c> by matching names, the smoothing, and the lost/found events.
        /// </summary>
        public void Apply(TrackState s, float deltaTime)
        {
            if (s == null)
            {
                throw new ArgumentNullException("s");
            }
            // A coasting state is the filters' extrapolation (Valid is false): shown for the few
            // frames until the tracker reports the prop lost.
            bool valid = s.Status == TrackStatus.Coasting || (s.Valid && s.Status != TrackStatus.Lost);
            if (valid != tracking)
            {
                tracking = valid;
                SkinnedMeshRenderer smr = Renderer();
                if (hideWhenLost && smr != null)
                {
                    smr.enabled = valid;
                }
                if (valid)
                {
                    onTrackingFound.Invoke();
                }
                else
                {
                    onTrackingLost.Invoke();
                }
            }
            if (!valid)
            {
                return;
            }
            Float3 p = CameraFrame.ToUnityPosition(s.Position);
            Quat q = CameraFrame.ToUnityRotation(s.Rotation);
            Vector3 position = new Vector3(p.X, p.Y, p.Z);
            Quaternion rotation = new Quaternion(q.X, q.Y, q.Z, q.W);
            if (meshImportedFromGltf)
            {
                // glTF importers map a glTF vertex v to (-x, y, z): the Unity mesh is F v with
                // F = diag(-1, 1, 1), so the rotation to apply is S R F = (S R S) * diag(-1, -1, 1),
                // the converted rotation after a half turn about the mesh's z.
                rotation = rotation * new Quaternion(0f, 0f, 1f, 0f);
            }
            if (cameraTransform != null)
            {
                position = cameraTransform.TransformPoint(position);
                rotation = cameraTransform.rotation * rotation;
            }
            Transform t = target != null ? target : transform;
            float frames = Math.Max(0f, deltaTime) * 60f;
            float kp = positionSmoothing > 0f ? 1f - Mathf.Pow(positionSmoothing, frames) : 1f;
            float kr = rotationSmoothing > 0f ? 1f - Mathf.Pow(rotationSmoothing, frames) : 1f;
            float kw = weightSmoothing > 0f ? 1f - Mathf.Pow(weightSmoothing, frames) : 1f;
            bool first = !hasApplied;
            t.position = first ? position : Vector3.Lerp(t.position, position, kp);
            t.rotation = first ? rotation : Quaternion.Slerp(t.rotation, rotation, kr);
            SkinnedMeshRenderer renderer = Renderer();
            int n = Math.Min(appliedWeights.Length, s.Weights.Length);
            for (int i = 0; i < n; i++)
            {
                float w = s.Weights[i];
                w = w < 0f ? 0f : (w > 1f ? 1f : w);
                appliedWeights[i] = first ? w : appliedWeights[i] + kw * (w - appliedWeights[i]);
                if (renderer != null && blendshapeIndex[i] >= 0)
                {
                    renderer.SetBlendShapeWeight(blendshapeIndex[i], 100f * appliedWeights[i]);
                }
            }
            hasApplied = true;
        }

        bool hasApplied;

        /// <summary>
        /// For code that drives the component without the native tracker (tests, replays): binds
        /// blendshape names in weight order for <see cref="Apply"/>; returns how many the mesh lacks.
        /// </summary>
        public int BindNames(string[] names)
        {
            if (names == null)
            {
                throw new ArgumentNullException("names");
            }
            return Bind(names);
        }
    }
}
