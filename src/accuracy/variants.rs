//! Method variants: a labelled `Method` per row of the bench and fidelity
//! tables. `variant` is the one place that turns a label into a method;
//! extend its match for new options (presets, corrections).

use serde::{Deserialize, Serialize};

use crate::fit::CorrectionBasis;
use crate::job::{CorrectionKind, CorrectionSpec, Method, MethodName, Preset, TrainingSet};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Variant {
    pub label: String,
    /// Replaces the job's whole `method` section.
    pub method: Method,
}

/// The rows of a table when none are asked for: the four methods with
/// their defaults.
pub const DEFAULT_VARIANTS: [&str; 5] = ["nonlinear-modal", "linear-modal", "kharevych", "average", "paper"];

/// Further labels: the ablation of README (one lever off at a time).
/// Any label with `+vn` appended has virtual nodes.
pub const EXTRA_VARIANTS: [&str; 12] = [
    "nm-scene",
    "lm-scene",
    "nm-local",
    "nm-no-harmonic",
    "nm-local-no-harmonic",
    "nm-no-shape",
    "nm-no-gravity",
    "nm-scale",
    "nm-mu-1e-1",
    "nm-mu-1e-3",
    "nm-train-6",
    "kharevych-corrected",
];

/// The method a label stands for, or None for an unknown label.
pub fn variant(label: &str) -> Option<Variant> {
    // any label with virtual nodes (`method.virtual_nodes`): `LABEL+vn`
    if let Some(base) = label.strip_suffix("+vn") {
        let mut v = variant(base)?;
        v.method.virtual_nodes = true;
        v.label = label.to_string();
        return Some(v);
    }
    let named = |name| Method {
        name,
        ..Method::default()
    };
    let nm = || named(MethodName::NonlinearModal);
    let corrected = |f: &dyn Fn(&mut CorrectionSpec)| {
        let mut m = nm();
        let mut c = CorrectionSpec::default();
        f(&mut c);
        m.correction = Some(c);
        m
    };
    let method = match label {
        "nonlinear-modal" => nm(),
        "linear-modal" => named(MethodName::LinearModal),
        "kharevych" => named(MethodName::Kharevych),
        "average" => named(MethodName::Average),
        // the paper as written: eq. 3 weights, its constraints, one level
        "paper" => Method {
            preset: Some(Preset::Paper),
            ..nm()
        },
        // the scene-aware training set (issue 13): modes by participation in
        // the load case's static response, which joins the fields, at its strain range
        "nm-scene" => Method {
            training_set: TrainingSet::Scene,
            ..nm()
        },
        "lm-scene" => Method {
            training_set: TrainingSet::Scene,
            ..named(MethodName::LinearModal)
        },
        // ablation (README): one lever off at a time
        "nm-local" => corrected(&|c| c.kind = CorrectionKind::None),
        "nm-no-harmonic" => Method {
            harmonic_weight: 0.0,
            ..nm()
        },
        "nm-local-no-harmonic" => Method {
            harmonic_weight: 0.0,
            correction: Some(CorrectionSpec::none()),
            ..nm()
        },
        "nm-no-shape" => corrected(&|c| c.shape_weight = 0.0),
        "nm-no-gravity" => corrected(&|c| c.static_weight = 0.0),
        // the correction's response rows at weight W: `nm-response-W`
        _ if label.starts_with("nm-response-") => {
            let w: f64 = label["nm-response-".len()..].parse().ok().filter(|w: &f64| *w >= 0.0)?;
            corrected(&|c| c.response_weight = w)
        }
        // the correction's iteration cap at N: `nm-iterations-N`
        _ if label.starts_with("nm-iterations-") => {
            let n: usize = label["nm-iterations-".len()..]
                .parse()
                .ok()
                .filter(|n: &usize| *n >= 1)?;
            corrected(&|c| c.max_iterations = n)
        }
        "nm-scale" => corrected(&|c| c.basis = CorrectionBasis::Scale),
        "nm-mu-1e-1" => corrected(&|c| c.regularization = 1e-1),
        "nm-mu-1e-3" => corrected(&|c| c.regularization = 1e-3),
        // trained on modes 1-6 only: 7-10 are held out (no shape rows either)
        "nm-train-6" => corrected(&|c| {
            c.modes = Some(6);
            c.shape_modes = Some(6);
        }),
        // the Rayleigh-quotient rows on the lowest N fine modes (N >= 10:
        // those above 10 without eigenvalue rows): `nm-shape-modes-N`,
        // `lm-shape-modes-N`
        _ if label.starts_with("nm-shape-modes-") || label.starts_with("lm-shape-modes-") => {
            let n: usize = label["nm-shape-modes-".len()..]
                .parse()
                .ok()
                .filter(|n: &usize| *n >= 1)?;
            let mut m = corrected(&|c| c.shape_modes = Some(n));
            if label.starts_with("lm-") {
                m.name = MethodName::LinearModal;
            }
            m
        }
        "kharevych-corrected" => Method {
            name: MethodName::Kharevych,
            correction: Some(CorrectionSpec::default()),
            ..Method::default()
        },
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
            "unknown method variant(s) {} (known: {}, {})",
            unknown.join(", "),
            DEFAULT_VARIANTS.join(", "),
            EXTRA_VARIANTS.join(", ")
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
