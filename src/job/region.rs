//! An axis-aligned box of the job's space: the fixed region and the held
//! region of a load case.

use serde::{Deserialize, Serialize};

/// Bounds inclusive (m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixedBox {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl FixedBox {
    pub fn contains(&self, p: &[f64; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}
