//! `.vtu` files written by `homogenizer export` and `homogenizer modes --vtk`
//! opened by a third-party reader (Python's meshio): counts and one array.

use std::path::Path;
use std::process::Command;

fn have_meshio() -> bool {
    Command::new("python3")
        .args(["-c", "import meshio"])
        .status()
        .is_ok_and(|s| s.success())
}

fn homogenizer(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_homogenizer"))
        .args(args)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn python(script: &str) -> String {
    let out = Command::new("python3")
        .args(["-c", script])
        .output()
        .expect("python3 runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn meshio_reads_result_and_modes_vtu() {
    if !have_meshio() {
        eprintln!("SKIPPED: python3 -c 'import meshio' fails (pip install meshio; .ci/run installs it)");
        return;
    }
    let dir = std::env::temp_dir().join(format!("homogenizer-vtu-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/vega/beam3");
    let p = |n: &str| dir.join(n).display().to_string();
    let job = homogenizer(&[
        "job",
        "--fine",
        &data.join("beam3_tet.veg").display().to_string(),
        "--fixed",
        &data.join("beam3.bou").display().to_string(),
        "--coarse-grid",
        "1x1x4",
        "--modes",
        "4",
    ]);
    std::fs::write(p("job.json"), &job).unwrap();
    homogenizer(&["run", &p("job.json"), "--out", &p("result.json"), "--quiet"]);
    homogenizer(&["export", &p("result.json"), "--vtk", &p("result.vtu")]);
    homogenizer(&[
        "modes",
        &p("job.json"),
        "--out",
        &p("modes.json"),
        "--vtk",
        &p("modes.vtu"),
        "--quiet",
    ]);

    let result: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("result.json")).unwrap()).unwrap();
    let elements = result["elements"].as_array().unwrap();
    let c11: Vec<f64> = elements
        .iter()
        .map(|e| e["elasticity"][0][0].as_f64().unwrap())
        .collect();
    let nv = result["coarse_mesh"]["vertices"].as_array().unwrap().len();
    let got = python(&format!(
        "import meshio, json\nm = meshio.read({:?})\nprint(json.dumps([len(m.points), len(m.cells_dict['tetra']), list(map(float, m.cell_data['C11'][0])), len(m.cell_data)]))",
        p("result.vtu")
    ));
    let got: (usize, usize, Vec<f64>, usize) = serde_json::from_str(got.trim()).unwrap();
    assert_eq!((got.0, got.1, got.3), (nv, elements.len(), 26));
    for (a, b) in got.2.iter().zip(&c11) {
        assert!((a - b).abs() <= 1e-12 * b.abs(), "C11 {a} vs {b}");
    }

    let modes: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("modes.json")).unwrap()).unwrap();
    let n_modes = modes["modes"].as_array().unwrap().len();
    let n_der = modes["modal_derivatives"].as_array().unwrap().len();
    let mode0_x1 = modes["modes"][0][3].as_f64().unwrap();
    let got = python(&format!(
        "import meshio, json\nm = meshio.read({:?})\nprint(json.dumps([len(m.points), len(m.cells_dict['tetra']), len(m.point_data), float(m.point_data['mode_0'][1][0])]))",
        p("modes.vtu")
    ));
    let got: (usize, usize, usize, f64) = serde_json::from_str(got.trim()).unwrap();
    assert_eq!((got.0, got.1, got.2), (208, 450, n_modes + n_der));
    assert!((got.3 - mode0_x1).abs() <= 1e-12 * mode0_x1.abs().max(1e-300));
    let _ = std::fs::remove_dir_all(&dir);
}
