//! A control request's bytes: a command or an error, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    let _ = twinlayer_wire::control::codec::decode_command(bytes);
    let _ = twinlayer_wire::control::codec::decode_reply(bytes);
});
