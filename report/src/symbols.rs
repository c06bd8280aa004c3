//! The paper's symbol for a scenario field, as figures label their axes:
//! `twin_control.gamma` is γ_t, `agent_control.lambda` λ_c. A label is
//! text with subscripts in braces after `_` (`γ_{t}`) and marks over
//! letters (Φ̂, d̄), as [`crate::text`] draws it.

/// The layers' control sections and the subscript of their gains.
const LAYERS: [(&str, &str); 2] = [("twin_control", "t"), ("agent_control", "c")];

/// A gain of a layer's law and its letter (the subscript added).
const GAINS: [(&str, &str); 7] =
    [("eta", "η"), ("mu", "μ"), ("gamma", "γ"), ("lambda", "λ"), ("epsilon", "ε"), ("trigger", "δ"), ("law", "law")];

/// The symbol of field `path`, or the path itself when it has none.
pub fn symbol(path: &str) -> String {
    for (section, sub) in LAYERS {
        let Some(field) = path.strip_prefix(section).and_then(|p| p.strip_prefix('.')) else { continue };
        if let Some((_, letter)) = GAINS.iter().find(|g| g.0 == field) {
            return format!("{letter}_{{{sub}}}");
        }
        return match (field, sub) {
            ("phi0", "t") => "Φ\u{302}(1)".into(),
            ("phi0", _) => "φ\u{302}(1)".into(),
            ("compensator_gain", _) => "γ".into(),
            ("d_bar", _) => "d\u{304}".into(),
            _ => path.to_owned(),
        };
    }
    match path {
        "topology.n" => "N".into(),
        _ => follower_field(path).unwrap_or_else(|| path.to_owned()),
    }
}

/// `follower[2].y0` or `follower[id=2].y0` as y_2(0).
fn follower_field(path: &str) -> Option<String> {
    let rest = path.strip_prefix("follower[")?;
    let (index, field) = rest.split_once("].")?;
    let id = index.strip_prefix("id=").unwrap_or(index);
    id.parse::<u32>().ok()?;
    match field {
        "y0" => Some(format!("y_{{{id}}}(0)")),
        "u0" => Some(format!("u_{{{id}}}(0)")),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::symbol;

    /// Guards the axes' symbols (finding: heat maps said
    /// `twin_control.gamma`, not γ_t): the gains of both layers, the
    /// initial estimates, a follower's field, and a path without a symbol.
    #[test]
    fn fields_have_the_papers_symbols() {
        assert_eq!(symbol("twin_control.gamma"), "γ_{t}");
        assert_eq!(symbol("agent_control.lambda"), "λ_{c}");
        assert_eq!(symbol("twin_control.phi0"), "Φ\u{302}(1)");
        assert_eq!(symbol("agent_control.d_bar"), "d\u{304}");
        assert_eq!(symbol("follower[id=3].y0"), "y_{3}(0)");
        assert_eq!(symbol("attack.fdi[0].value"), "attack.fdi[0].value");
        assert_eq!(symbol("twin_control.pid.kp"), "twin_control.pid.kp");
    }
}
