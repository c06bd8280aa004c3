//! A model expression: parsed or refused, evaluated and differentiated
//! when parsed, never a panic or a stack overflow.
#![no_main]

use libfuzzer_sys::fuzz_target;
use twinlayer_core::expr::Expr;

fuzz_target!(|text: &str| {
    if let Ok(e) = Expr::parse(text, &["y", "u", "k"]) {
        let _ = e.eval(&[0.5, -1.0, 3.0]);
        let _ = e.eval_checked(&[0.5, -1.0, 3.0], 1e-9);
        if let Ok(d) = e.try_derivative("u") {
            let _ = d.eval(&[0.5, -1.0, 3.0]);
        }
    }
});
