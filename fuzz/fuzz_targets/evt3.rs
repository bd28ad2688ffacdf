//! Any bytes given to the evt3 decoder end in events or a typed error, never a panic;
//! and as bare words, the AVX-512 chunk decoder and the word loop agree on them.
#![no_main]

use eventpoint::formats::Format;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    eventpoint::formats::fuzzing::decode(data, Some(Format::Evt3));
    eventpoint::formats::fuzzing::evt3_decoders_agree(data, Some(eventpoint::SensorSize::new(640, 480)));
});
