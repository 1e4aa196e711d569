//! Fuzzes `vrprops::fuzzing::npy`: any input must give a result or an error, never a panic, a
//! hang or an unbounded allocation (the entry point's doc says what it reads).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| vrprops::fuzzing::npy(data));
