//! A scenario file: loaded or refused with its location, and the first steps
//! of one that loads, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use twinlayer_core::scenario::{self, Overrides};
use twinlayer_core::sim::Sim;

fuzz_target!(|text: &str| {
    match scenario::load("fuzz.toml", text, &Overrides::default()) {
        Ok(s) => {
            if let Ok(mut sim) = Sim::new(&s) {
                for _ in 0..s.steps.min(20) {
                    if sim.step().is_err() {
                        break;
                    }
                }
            }
        }
        Err(e) => assert!(e.to_string().contains("fuzz.toml:"), "{e}"),
    }
});
