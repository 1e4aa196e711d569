// vrprops C# layer: the native library, its ABI check, errors and handles.
// No UnityEngine dependency. Thread rules: every method here is thread-safe.
using System;
using System.Runtime.InteropServices;
using System.Text;
using VrProps.Native;

namespace VrProps
{
    /// <summary>
    /// The native vrprops library (<c>libvrprops.so</c>, <c>vrprops.dll</c>, <c>libvrprops.dylib</c>):
    /// its version, and the one-time check that its ABI matches these bindings.
    /// </summary>
    public static class VrPropsLibrary
    {
        /// <summary>The C ABI version these bindings were generated for (<c>VRP_ABI_VERSION</c>).</summary>
        public const uint BindingsAbiVersion = 6;

        static readonly object Gate = new object();
        static volatile bool checkedOk;

        /// <summary>
        /// Loads the native library and checks its ABI version, once per process. Every public
        /// call of this layer does this first; call it yourself to fail early.
        /// </summary>
        /// <exception cref="VrPropsException">
        /// <see cref="VrPropsStatus.LibraryMissing"/> when the library cannot be loaded,
        /// <see cref="VrPropsStatus.AbiMismatch"/> when it was built for another ABI.
        /// </exception>
        public static void EnsureLoaded()
        {
            if (checkedOk)
            {
                return;
            }
            lock (Gate)
            {
                if (checkedOk)
                {
                    return;
                }
                uint abi;
                try
                {
                    abi = NativeMethods.vrp_abi_version();
                }
                catch (DllNotFoundException e)
                {
                    throw new VrPropsException(VrPropsStatus.LibraryMissing,
                        "the native library vrprops (libvrprops.so, vrprops.dll or libvrprops.dylib) could not be loaded: "
                        + "put it in the package's Plugins/<platform>/ folder (scripts/unity-plugin.sh does for Linux) "
                        + "or on the library search path (" + e.Message + ")", e);
                }
                catch (EntryPointNotFoundException e)
                {
                    throw new VrPropsException(VrPropsStatus.LibraryMissing,
                        "a library named vrprops was loaded but has no vrp_abi_version: it is not vrprops' native library ("
                        + e.Message + ")", e);
                }
                if (abi != BindingsAbiVersion)
                {
                    throw new VrPropsException(VrPropsStatus.AbiMismatch,
                        "the native vrprops library implements ABI version " + abi + " but these C# bindings were made for version "
                        + BindingsAbiVersion + ": use the native library and the Unity package of the same vrprops release");
                }
                checkedOk = true;
            }
        }

        /// <summary>The native library's version, e.g. "0.1.0".</summary>
        public static unsafe string Version
        {
            get
            {
                EnsureLoaded();
                return Interop.FromUtf8Z(NativeMethods.vrp_version());
            }
        }
    }

    /// <summary>Helpers shared by the public types (internal).</summary>
    internal static unsafe class Interop
    {
        internal unsafe delegate VrpStatus StringCall(byte* buf, UIntPtr len, UIntPtr* outLen);

        /// <summary>The calling thread's last native error message.</summary>
        internal static string LastError()
        {
            return CopyString((b, l, o) => NativeMethods.vrp_last_error_message(b, l, o), out _);
        }

        /// <summary>Throws a <see cref="VrPropsException"/> for a failed status.</summary>
        internal static void Check(VrpStatus status, string what)
        {
            if (status == VrpStatus.Ok)
            {
                return;
            }
            throw Failure(status, what);
        }

        internal static VrPropsException Failure(VrpStatus status, string what)
        {
            string message = LastError();
            if (string.IsNullOrEmpty(message))
            {
                message = "status " + (int)status;
            }
            return new VrPropsException((VrPropsStatus)(int)status, what + ": " + message);
        }

        /// <summary>
        /// Runs a native string getter: first into a 256-byte buffer, again with the size it asks
        /// for when that is short. Returns the status of the last call; the string is empty unless Ok.
        /// </summary>
        internal static string CopyString(StringCall call, out VrpStatus status)
        {
            int size = 256;
            status = VrpStatus.BufferTooSmall;
            for (int attempt = 0; attempt < 3; attempt++)
            {
                byte[] buf = new byte[size];
                UIntPtr needed = UIntPtr.Zero;
                fixed (byte* p = buf)
                {
                    status = call(p, (UIntPtr)(ulong)buf.Length, &needed);
                }
                if (status == VrpStatus.Ok)
                {
                    int n = (int)Math.Min((ulong)needed, (ulong)buf.Length);
                    return Encoding.UTF8.GetString(buf, 0, n);
                }
                if (status != VrpStatus.BufferTooSmall || (ulong)needed <= (ulong)size || (ulong)needed > int.MaxValue)
                {
                    return string.Empty;
                }
                size = (int)(ulong)needed;
            }
            return string.Empty;
        }

        /// <summary>A NUL-terminated UTF-8 copy of <paramref name="s"/>.</summary>
        internal static byte[] Utf8Z(string s)
        {
            int n = Encoding.UTF8.GetByteCount(s);
            byte[] b = new byte[n + 1];
            Encoding.UTF8.GetBytes(s, 0, s.Length, b, 0);
            return b;
        }

        /// <summary>Reads a NUL-terminated UTF-8 string (null pointer: empty).</summary>
        internal static string FromUtf8Z(byte* p)
        {
            if (p == null)
            {
                return string.Empty;
            }
            int n = 0;
            while (p[n] != 0)
            {
                n++;
            }
            byte[] b = new byte[n];
            Marshal.Copy((IntPtr)p, b, 0, n);
            return Encoding.UTF8.GetString(b);
        }
    }

    /// <summary>
    /// A native handle owned by one SafeHandle: invalid while NULL, taken with <see cref="Adopt"/>,
    /// freed exactly once (Dispose or the finalizer) by the subclass's <c>ReleaseHandle</c>.
    /// </summary>
    internal abstract class NativeHandle : SafeHandle
    {
        protected NativeHandle() : base(IntPtr.Zero, true)
        {
        }

        public override bool IsInvalid
        {
            get { return handle == IntPtr.Zero; }
        }

        /// <summary>Takes ownership of <paramref name="raw"/>.</summary>
        internal void Adopt(IntPtr raw)
        {
            SetHandle(raw);
        }
    }

    /// <summary>Owns a <c>VrpProp*</c>; freed exactly once, by Dispose or the finalizer.</summary>
    internal sealed class PropHandle : NativeHandle
    {
        protected override unsafe bool ReleaseHandle()
        {
            NativeMethods.vrp_prop_free((VrpProp*)handle);
            return true;
        }
    }

    /// <summary>Owns a <c>VrpCamera*</c>; freed exactly once, by Dispose or the finalizer.</summary>
    internal sealed class CameraHandle : NativeHandle
    {
        protected override unsafe bool ReleaseHandle()
        {
            NativeMethods.vrp_camera_free((VrpCamera*)handle);
            return true;
        }
    }

    /// <summary>
    /// Owns a <c>VrpTracker*</c> and holds a reference on its prop's handle, so the prop outlives
    /// every tracker opened on it whatever order Dispose and the finalizers run in.
    /// </summary>
    internal sealed class TrackerHandle : SafeHandle
    {
        PropHandle parent;

        internal TrackerHandle() : base(IntPtr.Zero, true)
        {
        }

        public override bool IsInvalid
        {
            get { return handle == IntPtr.Zero; }
        }

        /// <summary>Takes ownership of <paramref name="raw"/> and a reference on <paramref name="prop"/>.</summary>
        internal void Adopt(IntPtr raw, PropHandle prop)
        {
            bool added = false;
            prop.DangerousAddRef(ref added);
            if (added)
            {
                parent = prop;
            }
            SetHandle(raw);
        }

        protected override unsafe bool ReleaseHandle()
        {
            NativeMethods.vrp_tracker_free((VrpTracker*)handle);
            if (parent != null)
            {
                parent.DangerousRelease();
                parent = null;
            }
            return true;
        }
    }
}
