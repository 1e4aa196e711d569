// vrprops C# layer: registering the camera to the world from point pairs. No UnityEngine dependency.
using System;
using VrProps.Native;

namespace VrProps
{
    /// <summary>
    /// Collects point pairs (the prop's tracked position, converted to the world's handedness
    /// with <see cref="CameraFrame.ToUnityPosition"/>, and the same point touched in the world)
    /// and solves for the camera's pose in the world, <c>world = Rotation * camera + Position</c>,
    /// robust to wrong pairs (RANSAC + Kabsch). Dispose it when done. Threading: any thread, one
    /// call at a time (the native side serialises them).
    /// </summary>
    public sealed class CameraRegistration : IDisposable
    {
        readonly RegistrationHandle handle = new RegistrationHandle();

        /// <summary>Pairs added so far.</summary>
        public int Count { get; private set; }

        /// <summary>An empty registration.</summary>
        public unsafe CameraRegistration()
        {
            VrPropsLibrary.EnsureLoaded();
            VrpRegistration* raw = null;
            Interop.Check(NativeMethods.vrp_registration_new(&raw), "creating a registration");
            handle.Adopt((IntPtr)raw);
        }

        /// <summary>Adds a pair (metres, both in the world's handedness).</summary>
        /// <exception cref="VrPropsException">A non-finite point, or too many pairs.</exception>
        public unsafe void AddPair(Float3 camera, Float3 world)
        {
            float* c = stackalloc float[3];
            float* w = stackalloc float[3];
            c[0] = camera.X; c[1] = camera.Y; c[2] = camera.Z;
            w[0] = world.X; w[1] = world.Y; w[2] = world.Z;
            Interop.Check(NativeMethods.vrp_registration_add_pair((VrpRegistration*)handle.DangerousGetHandle(), c, w), "adding a registration pair");
            Count++;
        }

        /// <summary>
        /// Solves: the camera's pose in the world (<paramref name="rotation"/>, <paramref name="position"/>)
        /// and the RMS distance of the pairs that agree, metres.
        /// </summary>
        /// <exception cref="VrPropsException">Fewer than 3 pairs, pairs on one line, or none that agree.</exception>
        public unsafe float Solve(out Quat rotation, out Float3 position)
        {
            VrpPose pose;
            float rms;
            Interop.Check(NativeMethods.vrp_registration_solve((VrpRegistration*)handle.DangerousGetHandle(), &pose, &rms), "solving the registration");
            rotation = new Quat(pose.rotation[0], pose.rotation[1], pose.rotation[2], pose.rotation[3]);
            position = new Float3(pose.position[0], pose.position[1], pose.position[2]);
            return rms;
        }

        /// <summary>Frees the native registration.</summary>
        public void Dispose()
        {
            handle.Dispose();
        }
    }

    /// <summary>Owns a <c>VrpRegistration*</c>; freed exactly once, by Dispose or the finalizer.</summary>
    internal sealed class RegistrationHandle : NativeHandle
    {
        protected override unsafe bool ReleaseHandle()
        {
            NativeMethods.vrp_registration_free((VrpRegistration*)handle);
            return true;
        }
    }
}
