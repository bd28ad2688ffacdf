//! Format detection followed by whichever decoder it picks.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    eventpoint::formats::fuzzing::decode(data, None);
});
