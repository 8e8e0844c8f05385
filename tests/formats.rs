//! Mesh import/export: Vega/Gmsh/TetGen round trips, the real Vega meshes
//! (counts, materials, homogenization), malformed files (file + line), the
//! job's import fields, and `.vtu` files read back by meshio.

use std::path::{Path, PathBuf};
use std::time::Instant;

use homogenizer::formats::msh::MshVersion;
use homogenizer::formats::{FormatError, ImportedMesh, bou, msh, tetgen, veg};
use homogenizer::job::{Job, JobError, ValidJob, load_job};
use homogenizer::pipeline::{RunOptions, run};
use homogenizer::result::HomogenizationResult;
use serde_json::json;

fn vega(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/vega").join(rel)
}

/// Reads a .veg with includes from its directory.
fn read_veg(rel: &str) -> ImportedMesh {
    let path = vega(rel);
    let dir = path.parent().unwrap().to_path_buf();
    let inc = move |name: &str| {
        let p = dir.join(name);
        std::fs::read_to_string(&p)
            .map(|t| (p.display().to_string(), t))
            .map_err(|e| e.to_string())
    };
    veg::read(
        &path.display().to_string(),
        &std::fs::read_to_string(&path).unwrap(),
        &inc,
    )
    .expect("reads")
}

fn no_includes(name: &str) -> Result<(String, String), String> {
    Err(format!("no include {name}"))
}

const TURTLE: &str = "turtle/turtle-volumetric-heterogeneous.veg";

#[test]
fn turtle_counts_and_shell_materials() {
    let m = read_veg(TURTLE);
    assert_eq!((m.vertices.len(), m.tets.len()), (347, 1185));
    let shell_text = std::fs::read_to_string(vega("turtle/shellElementList.txt")).unwrap();
    let shell: Vec<usize> = shell_text
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().unwrap() - 1)
        .collect();
    assert!(!shell.is_empty());
    for t in 0..m.tets.len() {
        let e = m.materials[m.groups[t] as usize].youngs_modulus;
        let want = if shell.contains(&t) { 2.5e7 } else { 2.5e5 };
        assert_eq!(e, want, "tet {t}");
    }
}

#[test]
fn dragon_and_beam_counts() {
    let d = read_veg("asianDragon/asianDragon.veg");
    assert_eq!((d.vertices.len(), d.tets.len()), (959, 2591));
    assert!(d.groups.iter().all(|&g| d.material_names[g as usize] == "BODY"));
    let b = read_veg("beam3/beam3_tet.veg");
    assert_eq!((b.vertices.len(), b.tets.len()), (208, 450));
    let fixed = bou::read(
        "beam3.bou",
        &std::fs::read_to_string(vega("beam3/beam3.bou")).unwrap(),
        Some(208),
    )
    .unwrap();
    assert_eq!(fixed, vec![50, 51, 102, 103, 154, 155, 206, 207]);
}

/// The turtle with groups 1, 2 (Gmsh / TetGen style) instead of material indices.
fn turtle_grouped() -> ImportedMesh {
    let mut m = read_veg(TURTLE);
    for g in &mut m.groups {
        *g += 1;
    }
    m.materials.clear();
    m.material_names.clear();
    m
}

#[test]
fn round_trips_give_back_the_mesh() {
    let original = read_veg(TURTLE);
    let back = veg::read("t.veg", &veg::write(&original), &no_includes).unwrap();
    assert_eq!(back.vertices, original.vertices);
    assert_eq!(back.tets, original.tets);
    assert_eq!(back.groups, original.groups);
    assert_eq!(back.materials, original.materials);

    let grouped = turtle_grouped();
    for v in [MshVersion::V41, MshVersion::V22] {
        let back = msh::read("t.msh", &msh::write(&grouped, v)).unwrap();
        assert_eq!(back, grouped, "{v:?}");
    }
    let (node, ele) = tetgen::write(&grouped);
    assert_eq!(tetgen::read("t.node", &node, "t.ele", &ele).unwrap(), grouped);
}

#[test]
fn negative_tets_are_reoriented() {
    let mut m = turtle_grouped();
    for t in &mut m.tets {
        t.swap(0, 1);
    }
    let back = msh::read("t.msh", &msh::write(&m, MshVersion::V22)).unwrap();
    assert_eq!(back.reoriented, m.tets.len());
    assert_eq!(
        back.tets,
        turtle_grouped()
            .tets
            .iter()
            .map(|t| [t[1], t[0], t[3], t[2]])
            .collect::<Vec<_>>()
    );
}

/// The turtle's job in each format, with the same materials.
fn turtle_jobs() -> Vec<(&'static str, serde_json::Value)> {
    let dir = vega("turtle");
    let read = |n: &str| std::fs::read_to_string(dir.join(n)).unwrap();
    let grouped = turtle_grouped();
    let veg_mesh = read_veg(TURTLE);
    let materials = serde_json::to_value(&veg_mesh.materials).unwrap();
    let groups = json!({"1": 0, "2": 1});
    let (node, ele) = tetgen::write(&grouped);
    let common = |fine: serde_json::Value| json!({"fine_mesh": fine, "coarse_grid": {"cells": [2, 2, 2]}, "method": {"name": "average"}});
    vec![
        (
            "veg",
            common(
                json!({"format": "veg", "data": read("turtle-volumetric-heterogeneous.veg"),
                "files": {"shellElementList.txt": read("shellElementList.txt"), "nonShellElementList.txt": read("nonShellElementList.txt")}}),
            ),
        ),
        (
            "msh41",
            common(
                json!({"format": "msh", "data": msh::write(&grouped, MshVersion::V41), "materials": materials, "group_materials": groups}),
            ),
        ),
        (
            "msh22",
            common(
                json!({"format": "msh", "data": msh::write(&grouped, MshVersion::V22), "materials": materials, "group_materials": groups}),
            ),
        ),
        (
            "tetgen",
            common(
                json!({"format": "tetgen", "data": node, "files": {"ele": ele}, "materials": materials, "group_materials": groups}),
            ),
        ),
    ]
}

#[test]
fn the_same_mesh_from_every_format_gives_identical_results() {
    let mut results: Vec<(&str, Job, HomogenizationResult)> = Vec::new();
    for (name, v) in turtle_jobs() {
        let job = load_job(&v.to_string()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(job.fine_mesh.format.is_none() && job.fine_mesh.data.is_none());
        let r = run(&job, &RunOptions::default()).unwrap();
        results.push((name, job.into_job(), r));
    }
    let (_, job0, r0) = &results[0];
    for (name, job, r) in &results[1..] {
        assert_eq!(job.fine_mesh, job0.fine_mesh, "{name}");
        assert_eq!(r.elements, r0.elements, "{name}");
    }
}

fn expect_error(result: Result<ImportedMesh, FormatError>, file: &str, line: usize, contains: &str) {
    let e = result.expect_err("malformed input must fail");
    assert_eq!((e.file.as_str(), e.line), (file, line), "{e}");
    assert!(e.message.contains(contains), "{e} should mention {contains:?}");
}

const SMALL_VEG: &str = "# two tets\n*VERTICES\n5 3 0 0\n1 0 0 0\n2 1 0 0\n3 0 1 0\n4 0 0 1\n5 1 1 1\n\n*ELEMENTS\nTET\n2 4 0\n1 1 2 3 4\n2 2 3 4 5\n\n*MATERIAL m\nENU, 1000, 1e6, 0.3\n";

#[test]
fn small_veg_reads_with_one_and_zero_based_numbers() {
    let m = veg::read("s.veg", SMALL_VEG, &no_includes).unwrap();
    assert_eq!(m.tets.len(), 2);
    assert_eq!(m.groups, vec![0, 0], "no region: Vega gives the last material");
    let zero = SMALL_VEG
        .replace(
            "\n1 0 0 0\n2 1 0 0\n3 0 1 0\n4 0 0 1\n5 1 1 1",
            "\n0 0 0 0\n1 1 0 0\n2 0 1 0\n3 0 0 1\n4 1 1 1",
        )
        .replace("1 1 2 3 4\n2 2 3 4 5", "0 0 1 2 3\n1 1 2 3 4");
    let z = veg::read("z.veg", &zero, &no_includes).unwrap();
    assert_eq!(z.tets, m.tets);
    let none = SMALL_VEG.replace("\n*MATERIAL m\nENU, 1000, 1e6, 0.3\n", "\n");
    let d = veg::read("d.veg", &none, &no_includes).unwrap();
    assert_eq!(d.materials, vec![veg::VEGA_DEFAULT_MATERIAL]);
}

#[test]
fn malformed_veg_names_file_and_line() {
    let r = |t: &str| veg::read("s.veg", t, &no_includes);
    expect_error(
        r(&SMALL_VEG[..SMALL_VEG.find("2 2 3 4 5").unwrap()]),
        "s.veg",
        14,
        "2 elements declared",
    );
    expect_error(
        r(&SMALL_VEG.replace("5 3 0 0", "6 3 0 0")),
        "s.veg",
        10,
        "6 vertices declared",
    );
    expect_error(r(&SMALL_VEG.replace("2 1 0 0", "2 1 zero 0")), "s.veg", 5, "bad number");
    expect_error(
        r(&SMALL_VEG.replace("2 2 3 4 5", "2 2 3 4 9")),
        "s.veg",
        14,
        "vertex 9 does not exist",
    );
    expect_error(r(&format!("{SMALL_VEG}*BOGUS\n")), "s.veg", 18, "unknown section");
    expect_error(
        r(&SMALL_VEG.replace("ENU, 1000, 1e6, 0.3", "ENU, 1000, 1e6, 0.7")),
        "s.veg",
        17,
        "nu < 0.5",
    );
    expect_error(
        r(&format!("{SMALL_VEG}*SET s\n*INCLUDE missing.txt\n")),
        "s.veg",
        19,
        "missing.txt",
    );
    let inc = |_: &str| Ok(("inc.txt".to_string(), "1, 2,\n7\n".to_string()));
    let e = veg::read("s.veg", &format!("{SMALL_VEG}*SET s\n*INCLUDE inc.txt\n"), &inc).unwrap_err();
    assert_eq!((e.file.as_str(), e.line), ("inc.txt", 2), "{e}");
}

#[test]
fn malformed_msh_and_tetgen_name_file_and_line() {
    let m = turtle_grouped();
    let text = msh::write(&m, MshVersion::V22);
    let lines: Vec<&str> = text.lines().collect();
    let truncated = lines[..lines.len() - 10].join("\n");
    expect_error(
        msh::read("t.msh", &truncated),
        "t.msh",
        lines.len() - 9,
        "file ends early",
    );
    let first_el = lines.iter().position(|l| *l == "$Elements").unwrap() + 3;
    let with_line = |k: usize, new: &str| {
        let mut l = lines.clone();
        l[k - 1] = new;
        l.join("\n")
    };
    let el: Vec<&str> = lines[first_el - 1].split(' ').collect();
    let bad_number = format!("{} x {}", el[0], el[2..].join(" "));
    expect_error(
        msh::read("t.msh", &with_line(first_el, &bad_number)),
        "t.msh",
        first_el,
        "bad number",
    );
    let missing_node = format!("{} 9999", el[..el.len() - 1].join(" "));
    expect_error(
        msh::read("t.msh", &with_line(first_el, &missing_node)),
        "t.msh",
        first_el,
        "does not exist",
    );
    let wrong_count = text.replace(
        &format!("$Elements\n{}", m.tets.len()),
        &format!("$Elements\n{}", m.tets.len() - 1),
    );
    expect_error(
        msh::read("t.msh", &wrong_count),
        "t.msh",
        lines.len() - 1,
        "expected $EndElements",
    );
    expect_error(msh::read("t.msh", "junk\n"), "t.msh", 1, "outside");

    let (node, ele) = tetgen::write(&m);
    let bad_node = node.replacen("\n2 ", "\n2 nan? ", 1);
    expect_error(tetgen::read("t.node", &bad_node, "t.ele", &ele), "t.node", 4, "fields");
    let short = ele.lines().take(5).collect::<Vec<_>>().join("\n");
    expect_error(
        tetgen::read("t.node", &node, "t.ele", &short),
        "t.ele",
        6,
        "file ends early",
    );
    let bad_ref = ele.replacen(&format!("\n1 {} ", m.tets[0][0] + 1), "\n1 100000 ", 1);
    expect_error(
        tetgen::read("t.node", &node, "t.ele", &bad_ref),
        "t.ele",
        3,
        "node 100000 does not exist",
    );
    let e = bou::read("x.bou", "1,2,\n3,0\n", None).unwrap_err();
    assert_eq!((e.file.as_str(), e.line), ("x.bou", 2));
    let e = bou::read("x.bou", "1,2,\n3,500\n", Some(347)).unwrap_err();
    assert!(e.message.contains("500"), "{e}");
}

fn load_err(v: serde_json::Value) -> String {
    match load_job(&v.to_string()) {
        Ok(_) => panic!("should fail: {v}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn job_import_fields_are_checked() {
    let grid = json!({"cells": [1, 1, 1]});
    let mat = json!([{"youngs_modulus": 1e6, "poisson_ratio": 0.3, "density": 1000}]);
    let err = load_err(json!({"fine_mesh": {"format": "obj", "data": "x"}, "coarse_grid": grid}));
    assert!(
        err.contains("fine_mesh.format") && err.contains("unknown variant"),
        "{err}"
    );
    let err = load_err(
        json!({"fine_mesh": {"format": "veg", "data": SMALL_VEG, "vertices": [[0, 0, 0]]}, "coarse_grid": grid}),
    );
    assert!(err.contains("fine_mesh.vertices: give either"), "{err}");
    let err = load_err(json!({"fine_mesh": {"data": SMALL_VEG}, "coarse_grid": grid}));
    assert!(err.contains("fine_mesh.format: missing"), "{err}");
    let err = load_err(json!({"fine_mesh": {"format": "veg"}, "coarse_grid": grid}));
    assert!(err.contains("fine_mesh.data: missing"), "{err}");
    let with_inc = format!("{SMALL_VEG}*SET s\n*INCLUDE shell.txt\n");
    let err = load_err(
        json!({"fine_mesh": {"format": "veg", "data": with_inc, "files": {"other.txt": "1"}}, "coarse_grid": grid}),
    );
    assert!(
        err.contains("fine_mesh.data: line 19") && err.contains("shell.txt"),
        "{err}"
    );
    let err = load_err(
        json!({"fine_mesh": {"format": "veg", "data": with_inc, "files": {"shell.txt": "1, 3"}}, "coarse_grid": grid}),
    );
    assert!(
        err.contains("fine_mesh.files[\"shell.txt\"]: line 1") && err.contains("element 3"),
        "{err}"
    );
    let err = load_err(
        json!({"fine_mesh": {"format": "veg", "data": SMALL_VEG.replace("2 1 0 0", "2 1 0")}, "coarse_grid": grid}),
    );
    assert!(err.contains("fine_mesh.data: line 5"), "{err}");
    let m2 = json!([mat[0], mat[0]]);
    let msh_text = msh::write(&turtle_grouped(), MshVersion::V41);
    let err = load_err(json!({"fine_mesh": {"format": "msh", "data": msh_text}, "coarse_grid": grid}));
    assert!(err.contains("fine_mesh.materials: missing"), "{err}");
    let err = load_err(json!({"fine_mesh": {"format": "msh", "data": msh_text, "materials": m2}, "coarse_grid": grid}));
    assert!(err.contains("fine_mesh.group_materials: missing"), "{err}");
    let err = load_err(
        json!({"fine_mesh": {"format": "msh", "data": msh_text, "materials": m2, "group_materials": {"1": 0}}, "coarse_grid": grid}),
    );
    assert!(err.contains("group \"2\""), "{err}");
    let err = load_err(
        json!({"fine_mesh": {"format": "tetgen", "data": "1 3 0 0\n1 0 0 0\n", "materials": mat}, "coarse_grid": grid}),
    );
    assert!(err.contains(".ele"), "{err}");
    // A one-material job overrides the file's materials; the coarse mesh imports too.
    let job = load_job(
        &json!({"fine_mesh": {"format": "veg", "data": SMALL_VEG, "materials": mat},
            "coarse_mesh": {"format": "veg", "data": SMALL_VEG}, "method": {"modes": 2}})
        .to_string(),
    )
    .unwrap()
    .into_job();
    assert_eq!(job.fine_mesh.materials.len(), 1);
    assert_eq!(job.coarse_mesh.unwrap().tets.len(), 2);
    // An unresolved job handed straight to validation is refused.
    let mut raw: Job = homogenizer::job::parse_job(
        &json!({"fine_mesh": {"format": "veg", "data": SMALL_VEG}, "coarse_grid": grid, "method": {"modes": 2}})
            .to_string(),
    )
    .unwrap();
    assert!(
        homogenizer::job::validate(&raw)
            .errors
            .iter()
            .any(|p| p.field == "fine_mesh.format")
    );
    homogenizer::job::resolve_imports(&mut raw).unwrap();
    assert!(homogenizer::job::validate(&raw).errors.is_empty());
    let _ = JobError::Invalid(Vec::new());
}

/// Imports a Vega mesh with its .bou through `homogenizer job`'s library
/// path, homogenizes onto `cells`, checks the tensors; returns the result so
/// that the eigenfrequency-error validation (the `validate` module, being
/// written) can be added to each real-mesh test.
fn real_mesh(veg_rel: &str, bou_rel: &str, cells: [usize; 3]) -> (Job, HomogenizationResult) {
    let m = read_veg(veg_rel);
    let fixed = bou::read(
        bou_rel,
        &std::fs::read_to_string(vega(bou_rel)).unwrap(),
        Some(m.vertices.len()),
    )
    .unwrap();
    let mut fine = homogenizer::job::FineMesh::default();
    homogenizer::job::apply_materials(&mut fine, m, homogenizer::formats::MeshFormat::Veg).unwrap();
    let job = Job {
        fine_mesh: fine,
        coarse_mesh: None,
        coarse_grid: Some(homogenizer::job::CoarseGrid { cells }),
        fixed: Some(homogenizer::job::FixedSpec {
            vertices: Some(fixed),
            bbox: None,
        }),
        method: homogenizer::job::Method {
            modes: 6,
            ..Default::default()
        },
        validation: None,
        scene: None,
    };
    let report = homogenizer::job::validate(&job);
    assert!(report.errors.is_empty(), "{:?}", report.errors);
    let t = Instant::now();
    let r = run(&ValidJob::new(job.clone()).unwrap(), &RunOptions::default()).expect("pipeline runs");
    eprintln!(
        "{veg_rel}: {} vertices, {} tets -> grid {cells:?} ({} coarse tets): t_h {:.3} s",
        job.fine_mesh.vertices.len(),
        job.fine_mesh.tets.len(),
        r.elements.len(),
        t.elapsed().as_secs_f64()
    );
    for (k, e) in r.elements.iter().enumerate() {
        assert!(e.elasticity.iter().flatten().all(|x| x.is_finite()), "element {k}");
        assert!(e.fit.min_eigenvalue > 0.0, "element {k}: C not positive definite");
        assert!(e.density > 0.0 && e.density.is_finite(), "element {k}");
    }
    assert!(r.modes.frequencies_hz.iter().all(|f| f.is_finite() && *f > 0.0));
    (job, r)
}

/// Eigenfrequency errors of a real mesh's coarse model (6 modes, MAC-paired).
fn frequency_errors(name: &str, job: &Job, r: &HomogenizationResult) -> (f64, f64) {
    use homogenizer::accuracy::{coarse_model, fine_reference, frequency_report};
    let (fine, basis) = fine_reference(job, 6).unwrap();
    let report = frequency_report(job, &fine, &basis, &coarse_model(r).unwrap()).unwrap();
    eprintln!(
        "{name}: freq_err mean {:.1} %, max {:.1} %",
        100.0 * report.mean,
        100.0 * report.max
    );
    assert!(report.mean.is_finite() && report.max.is_finite());
    assert!(report.pairs.iter().all(|p| p.coarse_hz > 0.0 && p.mac > 0.0));
    (report.mean, report.max)
}

#[test]
fn real_mesh_turtle_heterogeneous() {
    let (job, r) = real_mesh(TURTLE, "turtle/turtle-volumetric.bou", [3, 3, 3]);
    let (mean, _) = frequency_errors("turtle", &job, &r);
    assert!(mean < 0.3, "turtle freq_err mean {mean} (measured 0.176)");
}

#[test]
fn real_mesh_dragon() {
    let (job, r) = real_mesh("asianDragon/asianDragon.veg", "asianDragon/asianDragon.bou", [3, 3, 3]);
    let (mean, _) = frequency_errors("dragon", &job, &r);
    // a 3x3x3 box grid over a dragon: most coarse elements are partly void
    assert!(mean < 0.75, "dragon freq_err mean {mean} (measured 0.48)");
}

#[test]
fn real_mesh_beam() {
    let (job, r) = real_mesh("beam3/beam3_tet.veg", "beam3/beam3.bou", [2, 10, 1]); // the beam runs along y
    let (mean, _) = frequency_errors("beam3", &job, &r);
    assert!(mean < 0.3, "beam3 freq_err mean {mean} (measured 0.115)");
}

/// Issue 14: a header's count is the input's claim. `usize::MAX` vertices
/// or tets declared in a three-line file aborted with "capacity overflow"
/// (and 10^12 asked for terabytes) before a line was read; now each file
/// fails on its missing lines.
#[test]
fn hostile_counts_in_headers_do_not_preallocate() {
    let huge = usize::MAX.to_string();
    let big = 1_000_000_000_000u64.to_string();
    for count in [&huge, &big] {
        let veg_text = format!("*VERTICES\n{count} 3 0 0\n1 0 0 0\n");
        let e = veg::read("h.veg", &veg_text, &no_includes).unwrap_err();
        assert_eq!(e.file.as_str(), "h.veg", "{e}");

        let node = format!("{count} 3 0 0\n1 0 0 0\n");
        let e = tetgen::read("h.node", &node, "h.ele", "1 4 0\n1 1 1 1 1\n").unwrap_err();
        assert!(e.message.contains("file ends early"), "{e}");
        let node = "4 3 0 0\n1 0 0 0\n2 1 0 0\n3 0 1 0\n4 0 0 1\n";
        let e = tetgen::read("h.node", node, "h.ele", &format!("{count} 4 0\n1 1 2 3 4\n")).unwrap_err();
        assert!(e.message.contains("file ends early"), "{e}");

        let msh41 = format!(
            "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Entities\n{count} {count} {count} 1\n$EndEntities\n\
             $Nodes\n1 {count} 1 {count}\n3 1 0 {count}\n1\n$EndNodes\n"
        );
        let e = msh::read("h.msh", &msh41).unwrap_err();
        assert_eq!(e.file.as_str(), "h.msh", "{e}");
        let msh41 =
            format!("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 {count} 1 {count}\n3 1 0 {count}\n1\n$EndNodes\n");
        let e = msh::read("h.msh", &msh41).unwrap_err();
        assert!(
            e.message.contains("file ends early") || e.message.contains("expected"),
            "{e}"
        );
    }
}

/// Found by the fuzzer (tests/fuzz_corpus.rs): `*MATERIAL m x` was read as
/// the material "m x", which the `.veg` writer's `*REGION` line (`set,
/// material`) cannot name, so a written mesh did not read back. A material
/// or set name is one word; others are refused naming the name.
#[test]
fn veg_material_and_set_names_with_a_blank_are_refused() {
    let mesh = "*VERTICES\n4 3 0 0\n1 0 0 0\n2 1 0 0\n3 0 1 0\n4 0 0 1\n*ELEMENTS\nTET\n1 4 0\n1 1 2 3 4\n";
    let with_material = format!("{mesh}*MATERIAL m*INCLUDE 1\nENU, 1000, 1e6, 0.3\n");
    let e = veg::read("n.veg", &with_material, &no_includes).unwrap_err();
    assert_eq!(e.line, 11, "{e}");
    assert!(e.message.contains("material name \"m*INCLUDE 1\" has a blank"), "{e}");
    let with_set = format!("{mesh}*SET my set\n1\n");
    let e = veg::read("n.veg", &with_set, &no_includes).unwrap_err();
    assert!(e.message.contains("set name \"my set\" has a blank or a comma"), "{e}");
    let fine = format!("{mesh}*MATERIAL m\nENU, 1000, 1e6, 0.3\n*SET s\n1\n*REGION\ns, m\n");
    let m = veg::read("n.veg", &fine, &no_includes).unwrap();
    let again = veg::read("w.veg", &veg::write(&m), &no_includes).unwrap();
    assert_eq!(again.tets, m.tets);
}
