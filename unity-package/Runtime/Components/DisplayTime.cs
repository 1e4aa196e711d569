// vrprops Unity helper: the time at which the frame being prepared will be shown.
using System;
using System.Collections.Generic;
using UnityEngine;
using UnityEngine.XR;

namespace VrProps.Unity
{
    /// <summary>
    /// The predicted display time of the frame Unity is preparing, nanoseconds on the library's
    /// clock (<see cref="VrPropTracker.ClockNowNs"/>), for <see cref="VrPropTracker.TryGetAt"/>:
    /// <list type="bullet">
    /// <item><see cref="Provider"/> when set: an exact time from the XR runtime (e.g. an OpenXR
    /// feature that reads <c>XrFrameState.predictedDisplayTime</c> after <c>xrWaitFrame</c> and
    /// converts it to this clock);</item>
    /// <item>with a running XR display: now plus <see cref="FramesAhead"/> display periods (from
    /// <c>XRDisplaySubsystem.TryGetDisplayRefreshRate</c>): Unity's main thread works one frame
    /// ahead of the render thread, and the frame is shown at the middle of the next period;</item>
    /// <item>without one (a flat screen): now, the frame's time.</item>
    /// </list>
    /// Main thread only (XR subsystems).
    /// </summary>
    public static class DisplayTime
    {
        /// <summary>An exact predicted display time on the library's clock, or null.</summary>
        public static Func<ulong> Provider;

        /// <summary>Display periods between this frame's Update and its photons (an estimate; 2 suits a multithreaded renderer).</summary>
        public static float FramesAhead = 2f;

        static readonly List<XRDisplaySubsystem> displays = new List<XRDisplaySubsystem>();

        /// <summary>The refresh rate of the running XR display, Hz, or 0 without one.</summary>
        public static float XrRefreshRate()
        {
            displays.Clear();
            SubsystemManager.GetSubsystems(displays);
            foreach (XRDisplaySubsystem d in displays)
            {
                float hz;
                if (d.running && d.TryGetDisplayRefreshRate(out hz) && hz > 0f)
                {
                    return hz;
                }
            }
            return 0f;
        }

        /// <summary>The predicted display time now (see the class).</summary>
        public static ulong PredictedNs()
        {
            if (Provider != null)
            {
                return Provider();
            }
            ulong now = VrPropTracker.ClockNowNs();
            float hz = XrRefreshRate();
            if (hz <= 0f)
            {
                return now;
            }
            return now + (ulong)(Math.Max(0f, FramesAhead) * 1e9 / hz);
        }
    }
}
