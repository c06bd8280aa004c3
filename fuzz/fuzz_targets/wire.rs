//! A message's bytes as they cross between hosts: a message or an error,
//! never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    let _ = twinlayer_wire::bytes::decode(bytes);
    let _ = twinlayer_wire::bytes::decode_raw(bytes);
});
