// vrprops C# layer: errors. No UnityEngine dependency (compiled and tested with Mono's mcs).
using System;

namespace VrProps
{
    /// <summary>
    /// The status of a failed native call. The numbers are the C API's <c>VrpStatus</c> codes
    /// (fixed, never reused); the negative ones come from this C# layer.
    /// </summary>
    public enum VrPropsStatus
    {
        /// <summary>Success (never carried by an exception).</summary>
        Ok = 0,
        /// <summary>A required argument was null.</summary>
        NullArgument = 1,
        /// <summary>A buffer was too small (handled inside this layer).</summary>
        BufferTooSmall = 2,
        /// <summary>An argument is out of range or malformed.</summary>
        InvalidArgument = 3,
        /// <summary>A file could not be read or written (e.g. a missing prop folder).</summary>
        Io = 4,
        /// <summary>A file's content is malformed or unsupported (e.g. a prop of another format version).</summary>
        Format = 5,
        /// <summary>Nothing has been tracked yet.</summary>
        NoFrame = 6,
        /// <summary>Not available for this object (e.g. ground truth of a camera).</summary>
        NotAvailable = 7,
        /// <summary>The call does not fit the object's state (e.g. Step while running).</summary>
        WrongState = 8,
        /// <summary>ONNX Runtime is missing or failed; the message says what to install.</summary>
        Runtime = 9,
        /// <summary>The capture device failed.</summary>
        Capture = 10,
        /// <summary>The source has no more frames.</summary>
        EndOfStream = 11,
        /// <summary>A failure inside vrprops (a caught Rust panic, a worker thread that could not start or panicked); please report it.</summary>
        Internal = 99,
        /// <summary>The native library vrprops was not found.</summary>
        LibraryMissing = -1,
        /// <summary>The native library's ABI version differs from these bindings'.</summary>
        AbiMismatch = -2,
    }

    /// <summary>
    /// A native vrprops call failed. <see cref="Status"/> says how; <see cref="Exception.Message"/>
    /// carries the native library's message (what failed, where, and what to do).
    /// Argument errors found before the native call are the standard
    /// <see cref="ArgumentException"/> family, and calls on disposed objects throw
    /// <see cref="ObjectDisposedException"/>.
    /// </summary>
    [Serializable]
    public class VrPropsException : Exception
    {
        /// <summary>The status code of the failed call.</summary>
        public VrPropsStatus Status { get; private set; }

        /// <summary>An exception with a status and a message.</summary>
        public VrPropsException(VrPropsStatus status, string message) : base(message)
        {
            Status = status;
        }

        /// <summary>An exception with a status, a message and the exception that caused it.</summary>
        public VrPropsException(VrPropsStatus status, string message, Exception inner) : base(message, inner)
        {
            Status = status;
        }
    }
}
