//! Every built-in scene by name: what `homogenizer example NAME`, `bench
//! --scene NAME` and `fidelity --scenes ...` accept (with parameters:
//! `spec`).

/// The scene names, in the order tables list them: BENCHMARKS.md's three,
/// then the held-out scenes of issue 12.
pub const SCENE_NAMES: [&str; 17] = [
    "bar-swing",
    "bar-twist",
    "bar-sag",
    "oblique-layers",
    "inclusions",
    "contrast-10",
    "contrast-100",
    "contrast-1000",
    "contrast-10000",
    "density-layers",
    "slotted-bar",
    "turtle-3x3x3",
    "turtle-5x5x5",
    "dragon-3x3x3",
    "dragon-5x5x5",
    "beam3-1x5x1",
    "beam3-2x10x1",
];
