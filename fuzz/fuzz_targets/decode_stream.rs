//! Fuzzes the stream decoder: any bytes must parse and decode to a value or a
//! `CodecError`, never a panic, a hang or an unbounded allocation.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rigstream_codec::StreamFile;

fuzz_target!(|data: &[u8]| {
    if let Ok(stream) = StreamFile::read(data) {
        let _ = stream.decode_all();
    }
});
