//! The binary's own modules (not part of the library): the argument definitions.

pub mod args;
