//! The one error type of the mesh module.

use std::fmt;
use std::path::PathBuf;

/// Where in a file a problem was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// Nowhere in particular (the file as a whole).
    File,
    /// A 1-based line of a text file (OBJ, MTL, ASCII PLY, PLY header).
    Line(usize),
    /// A 0-based byte offset in a binary file (binary PLY, GLB).
    Offset(u64),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::File => Ok(()),
            Location::Line(l) => write!(f, ", line {l}"),
            Location::Offset(o) => write!(f, ", byte offset {o}"),
        }
    }
}

/// What kind of problem a [`MeshError::Format`] is, for callers and tests that branch on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Problem {
    /// The file ends before the data it announces.
    Truncated,
    /// The file does not start with the signature of its format.
    BadMagic,
    /// Text that is not valid UTF-8.
    NotUtf8,
    /// A NaN or infinite number where a finite one is needed.
    NonFinite,
    /// An index that points past the data it indexes.
    IndexOutOfRange,
    /// A count or size larger than the file can hold, or than vrprops accepts.
    TooLarge,
    /// A malformed statement, token or structure.
    Syntax,
    /// Valid in the format, but not something vrprops can use.
    Unsupported,
    /// Parts of the file contradict each other.
    Inconsistent,
}

/// Errors of mesh import, export and validation. Every message says what is wrong, where, and
/// what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read.
    #[error("cannot read '{path}': {source} (check the path and its permissions)")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file could not be written.
    #[error("cannot write '{path}': {source} (check that the folder exists and is writable)")]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file's content is malformed or unusable.
    #[error("'{path}'{location}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// Where in the file.
        location: Location,
        /// The kind of problem.
        problem: Problem,
        /// What is wrong and what to do.
        message: String,
    },
    /// A file that the mesh refers to (material library, texture, buffer) is missing.
    #[error("'{path}'{location}: cannot open '{missing}', which it refers to: {source} (put the file beside the mesh or fix the reference)")]
    MissingFile {
        /// The referring file.
        path: PathBuf,
        /// Where the reference is.
        location: Location,
        /// The file that could not be opened.
        missing: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The mesh has no triangles.
    #[error("'{path}': the mesh has no faces; a prop needs a triangle surface (export the scan as a mesh, not a point cloud)")]
    NoFaces {
        /// The file.
        path: PathBuf,
    },
    /// The extension is not one of the supported formats.
    #[error("'{path}': unsupported mesh format '{extension}'; use .obj, .ply, .gltf or .glb")]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
        /// Its extension.
        extension: String,
    },
    /// An in-memory mesh breaks an invariant of [`crate::mesh::Mesh`].
    #[error("invalid mesh: {0}")]
    Invalid(String),
}

impl MeshError {
    /// A [`MeshError::Format`] for `path` at `location`.
    pub(crate) fn format(
        path: &std::path::Path,
        location: Location,
        problem: Problem,
        message: impl Into<String>,
    ) -> MeshError {
        MeshError::Format {
            path: path.to_path_buf(),
            location,
            problem,
            message: message.into(),
        }
    }

    /// The problem kind of a format error, if it is one.
    pub fn problem(&self) -> Option<Problem> {
        match self {
            MeshError::Format { problem, .. } => Some(*problem),
            _ => None,
        }
    }

    /// The location of a format or missing-file error.
    pub fn location(&self) -> Option<Location> {
        match self {
            MeshError::Format { location, .. } | MeshError::MissingFile { location, .. } => {
                Some(*location)
            }
            _ => None,
        }
    }
}
