//! Any bytes given to the MCAP event-packet decoder end in events or a typed error.
#![no_main]

use eventpoint::formats::Format;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    eventpoint::formats::fuzzing::decode(data, Some(Format::Mcap));
});
