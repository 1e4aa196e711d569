// vrprops C# layer: a loaded prop. No UnityEngine dependency.
using System;
using System.Collections.ObjectModel;
using VrProps.Native;

namespace VrProps
{
    /// <summary>
    /// A prop package (<c>NAME.vrprop</c> folder: prop.json, model.glb, model.onnx) loaded by the
    /// native library. Dispose it when done; trackers opened on it keep it alive until they are
    /// disposed too. Thread-safe: every member may be used from any thread.
    /// </summary>
    public sealed class VrProp : IDisposable
    {
        internal readonly PropHandle Handle;

        /// <summary>The folder it was loaded from.</summary>
        public string Path { get; private set; }

        /// <summary>The prop's name (prop.json).</summary>
        public string Name { get; private set; }

        /// <summary>
        /// The blend weights' names in the order the tracker reports them (<c>pc1+</c>, <c>pc1-</c>, ...):
        /// the morph target names of model.glb. Empty for a rigid prop.
        /// </summary>
        public ReadOnlyCollection<string> BlendshapeNames { get; private set; }

        /// <summary>Number of blend weights (twice the shape components; 0 for a rigid prop).</summary>
        public int BlendshapeCount
        {
            get { return BlendshapeNames.Count; }
        }

        volatile bool disposed;

        /// <summary>True once disposed (the native prop may live on in its trackers).</summary>
        public bool IsDisposed
        {
            get { return disposed; }
        }

        VrProp(PropHandle handle, string path)
        {
            Handle = handle;
            Path = path;
        }

        /// <summary>Loads the prop folder at <paramref name="path"/>.</summary>
        /// <exception cref="ArgumentNullException">path is null.</exception>
        /// <exception cref="ArgumentException">path is empty or contains a NUL character.</exception>
        /// <exception cref="VrPropsException">
        /// <see cref="VrPropsStatus.Io"/> (a missing folder or file), <see cref="VrPropsStatus.Format"/>
        /// (a malformed or other-version prop.json, a mesh that does not match), or a library problem.
        /// </exception>
        public static unsafe VrProp Load(string path)
        {
            if (path == null)
            {
                throw new ArgumentNullException("path");
            }
            if (path.Length == 0 || path.IndexOf('\0') >= 0)
            {
                throw new ArgumentException("the prop path must be a non-empty folder path without NUL characters", "path");
            }
            VrPropsLibrary.EnsureLoaded();
            byte[] p = Interop.Utf8Z(path);
            PropHandle handle = new PropHandle();
            VrpProp* raw = null;
            VrpStatus status;
            fixed (byte* pp = p)
            {
                status = NativeMethods.vrp_prop_load(pp, &raw);
            }
            if (status != VrpStatus.Ok)
            {
                handle.Dispose();
                throw Interop.Failure(status, "loading the prop " + path);
            }
            handle.Adopt((IntPtr)raw);
            VrProp prop = new VrProp(handle, path);
            try
            {
                prop.ReadMetadata();
            }
            catch
            {
                prop.Dispose();
                throw;
            }
            return prop;
        }

        unsafe void ReadMetadata()
        {
            IntPtr raw = Handle.DangerousGetHandle();
            VrpStatus status;
            Name = Interop.CopyString((b, l, o) => NativeMethods.vrp_prop_name((VrpProp*)raw, b, l, o), out status);
            Interop.Check(status, "reading the prop's name");
            uint count = NativeMethods.vrp_prop_blendshape_count((VrpProp*)raw);
            string[] names = new string[count];
            for (uint i = 0; i < count; i++)
            {
                uint index = i;
                names[i] = Interop.CopyString((b, l, o) => NativeMethods.vrp_prop_blendshape_name((VrpProp*)raw, index, b, l, o), out status);
                Interop.Check(status, "reading blendshape name " + i);
            }
            BlendshapeNames = new ReadOnlyCollection<string>(names);
        }

        /// <summary>The index of blend weight <paramref name="name"/>, or -1.</summary>
        public int IndexOf(string name)
        {
            return BlendshapeNames.IndexOf(name);
        }

        /// <summary>Frees the native prop (trackers opened on it keep it until they are disposed).</summary>
        public void Dispose()
        {
            disposed = true;
            Handle.Dispose();
        }
    }
}
