//! Method variants: a labelled `Method` per row of the bench and fidelity
//! tables. `variant` is the one place that turns a label into a method;
//! extend its match for new options (presets, corrections).

use serde::{Deserialize, Serialize};

use crate::job::{Method, MethodName};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Variant {
    pub label: String,
    /// Replaces the job's whole `method` section.
    pub method: Method,
}

/// The rows of a table when none are asked for: the four methods with
/// their defaults.
pub const DEFAULT_VARIANTS: [&str; 4] = ["nonlinear-modal", "linear-modal", "kharevych", "average"];

/// The method a label stands for, or None for an unknown label.
pub fn variant(label: &str) -> Option<Variant> {
    let named = |name| Method {
        name,
        ..Method::default()
    };
    let method = match label {
        "nonlinear-modal" => named(MethodName::NonlinearModal),
        "linear-modal" => named(MethodName::LinearModal),
        "kharevych" => named(MethodName::Kharevych),
        "average" => named(MethodName::Average),
        _ => return None,
    };
    Some(Variant {
        label: label.to_string(),
        method,
    })
}

/// Variants by label (`DEFAULT_VARIANTS` when empty); the error names the
/// unknown labels.
pub fn variants(labels: &[String]) -> Result<Vec<Variant>, String> {
    if labels.is_empty() {
        return Ok(DEFAULT_VARIANTS.iter().filter_map(|l| variant(l)).collect());
    }
    let unknown: Vec<&str> = labels
        .iter()
        .filter(|l| variant(l).is_none())
        .map(String::as_str)
        .collect();
    if !unknown.is_empty() {
        return Err(format!(
            "unknown method variant(s) {} (known: {})",
            unknown.join(", "),
            DEFAULT_VARIANTS.join(", ")
        ));
    }
    Ok(labels.iter().filter_map(|l| variant(l)).collect())
}

/// A variant for each method name with its defaults (label = the name).
pub fn of_names(names: &[MethodName]) -> Vec<Variant> {
    names
        .iter()
        .map(|&name| Variant {
            label: serde_json::to_value(name)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_else(|| format!("{name:?}")),
            method: Method {
                name,
                ..Method::default()
            },
        })
        .collect()
}
