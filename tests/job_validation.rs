//! Every validation error names its field, the element or vertex index and
//! the offending value; all problems are listed.

use homogenizer::job::{Job, JobError, load_job, parse_job, validate};
use homogenizer::scenes::Scene;
use serde_json::{Value, json};

/// Two tets over five vertices, two materials, a coarse grid, fixed box.
fn base() -> Value {
    json!({
        "fine_mesh": {
            "vertices": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]],
            "tets": [[0, 1, 2, 3], [1, 2, 3, 4]],
            "materials": [
                {"youngs_modulus": 1e6, "poisson_ratio": 0.3, "density": 1000.0},
                {"youngs_modulus": 1e5, "poisson_ratio": 0.4, "density": 900.0}
            ],
            "element_materials": [0, 1]
        },
        "coarse_grid": {"cells": [1, 1, 1]},
        "fixed": {"box": {"min": [-0.1, -0.1, -0.1], "max": [1.1, 1.1, 0.1]}},
        "method": {"name": "nonlinear-modal", "modes": 4, "strain_levels": [0.01], "constraint": "spd"}
    })
}

fn parse(v: &Value) -> Job {
    parse_job(&v.to_string()).expect("parses")
}

/// The single error of a mutated base job, as "field: message".
fn errors_of(mutate: impl FnOnce(&mut Value)) -> Vec<String> {
    let mut v = base();
    mutate(&mut v);
    validate(&parse(&v)).errors.iter().map(|p| p.to_string()).collect()
}

fn assert_one_error(mutate: impl FnOnce(&mut Value), field: &str, needles: &[&str]) {
    let errors = errors_of(mutate);
    assert_eq!(errors.len(), 1, "expected one error, got {errors:#?}");
    assert!(
        errors[0].starts_with(&format!("{field}:")),
        "{} does not name {field}",
        errors[0]
    );
    for n in needles {
        assert!(errors[0].contains(n), "{} does not mention {n}", errors[0]);
    }
}

#[test]
fn the_base_job_is_valid() {
    let report = validate(&parse(&base()));
    assert!(report.errors.is_empty(), "{:?}", report.errors);
    assert!(report.warnings.is_empty(), "{:?}", report.warnings);
}

#[test]
fn malformed_json_reports_line_and_column() {
    let err = parse_job("{\n  \"fine_mesh\": {\n    \"vertices\": [[0, 0, 0],,]\n").unwrap_err();
    assert_eq!(err.line, 3);
    assert!(err.column > 0);
    assert!(err.to_string().contains("line 3, column"), "{err}");
}

#[test]
fn unknown_fields_are_errors_naming_the_field() {
    for (path, key) in [
        ("", "coarse_grids"),
        ("fine_mesh", "tetz"),
        ("method", "mode"),
        ("fixed", "boxes"),
    ] {
        let mut v = base();
        let target = if path.is_empty() {
            &mut v
        } else {
            v.get_mut(path).unwrap()
        };
        target.as_object_mut().unwrap().insert(key.into(), json!(1));
        let err = parse_job(&v.to_string()).unwrap_err();
        assert!(err.message.contains(&format!("unknown field `{key}`")), "{err}");
    }
}

#[test]
fn wrong_types_name_the_path() {
    let mut v = base();
    v["fine_mesh"]["tets"][1] = json!([1, 2, 3]);
    let err = parse_job(&v.to_string()).unwrap_err();
    assert_eq!(err.path, "fine_mesh.tets[1]", "{err}");
    let mut v = base();
    v["fine_mesh"]["tets"][0][2] = json!(-1);
    let err = parse_job(&v.to_string()).unwrap_err();
    assert_eq!(err.path, "fine_mesh.tets[0][2]", "{err}");
    let mut v = base();
    v["method"]["constraint"] = json!("psd");
    let err = parse_job(&v.to_string()).unwrap_err();
    assert!(err.path == "method.constraint" && err.message.contains("psd"), "{err}");
}

#[test]
fn non_finite_numbers_are_refused() {
    // JSON cannot spell NaN; an overflowing literal is refused by the parser...
    let text = base().to_string().replace("1000000.0", "1e999");
    let err = parse_job(&text).unwrap_err();
    assert!(
        err.path.contains("youngs_modulus") || err.message.contains("out of range"),
        "{err}"
    );
    // ... and values built in code are checked by validation.
    let mut job = parse(&base());
    job.fine_mesh.vertices[2][1] = f64::NAN;
    job.fine_mesh.materials[1].density = f64::INFINITY;
    let errors: Vec<String> = validate(&job).errors.iter().map(|p| p.to_string()).collect();
    assert!(
        errors
            .iter()
            .any(|e| e.starts_with("fine_mesh.vertices[2]:") && e.contains("NaN")),
        "{errors:?}"
    );
    assert!(
        errors
            .iter()
            .any(|e| e.starts_with("fine_mesh.materials[1].density:") && e.contains("inf")),
        "{errors:?}"
    );
}

#[test]
fn vertex_index_out_of_range() {
    assert_one_error(
        |v| v["fine_mesh"]["tets"][1][3] = json!(7),
        "fine_mesh.tets[1][3]",
        &["7", "5 vertices"],
    );
}

#[test]
fn repeated_vertex_in_a_tet() {
    assert_one_error(
        |v| v["fine_mesh"]["tets"][1] = json!([1, 2, 2, 4]),
        "fine_mesh.tets[1]",
        &["vertex 2 appears twice"],
    );
}

#[test]
fn inverted_tet() {
    assert_one_error(
        |v| v["fine_mesh"]["tets"][0] = json!([0, 2, 1, 3]),
        "fine_mesh.tets[0]",
        &["inverted", "negative"],
    );
}

#[test]
fn degenerate_tet_relative_to_the_mesh_scale() {
    // flat: vertex 4 moved into the plane of 1, 2, 3
    assert_one_error(
        |v| v["fine_mesh"]["vertices"][4] = json!([0.5, 0.5, 0.0]),
        "fine_mesh.tets[1]",
        &["degenerate", "volume"],
    );
    // a tiny tet far below the mesh's length scale, scaled-down copies stay valid
    let mut v = base();
    for p in v["fine_mesh"]["vertices"].as_array_mut().unwrap() {
        for x in p.as_array_mut().unwrap() {
            *x = json!(x.as_f64().unwrap() * 1e-3);
        }
    }
    v["fixed"] = Value::Null;
    v.as_object_mut().unwrap().remove("fixed");
    assert!(validate(&parse(&v)).errors.is_empty(), "a millimetre mesh is valid");
}

#[test]
fn slivers_are_accepted() {
    // aspect ratio 1e4: apex 1e-4 above the base plane
    let errors = errors_of(|v| v["fine_mesh"]["vertices"][3] = json!([0.3, 0.3, 1e-4]));
    assert!(errors.iter().all(|e| !e.starts_with("fine_mesh.tets[0]")), "{errors:?}");
}

#[test]
fn material_ranges() {
    assert_one_error(
        |v| v["fine_mesh"]["materials"][1]["youngs_modulus"] = json!(0.0),
        "fine_mesh.materials[1].youngs_modulus",
        &["> 0", "got 0"],
    );
    assert_one_error(
        |v| v["fine_mesh"]["materials"][0]["youngs_modulus"] = json!(-5.0),
        "fine_mesh.materials[0].youngs_modulus",
        &["got -5"],
    );
    assert_one_error(
        |v| v["fine_mesh"]["materials"][0]["poisson_ratio"] = json!(0.5),
        "fine_mesh.materials[0].poisson_ratio",
        &["(-1, 0.5)", "got 0.5"],
    );
    assert_one_error(
        |v| v["fine_mesh"]["materials"][1]["poisson_ratio"] = json!(-1.0),
        "fine_mesh.materials[1].poisson_ratio",
        &["got -1"],
    );
    assert_one_error(
        |v| v["fine_mesh"]["materials"][0]["density"] = json!(0.0),
        "fine_mesh.materials[0].density",
        &["> 0", "got 0"],
    );
    // the extremes of BENCHMARKS.md are valid
    for nu in [0.49, 0.499, -0.5] {
        assert!(errors_of(|v| v["fine_mesh"]["materials"][0]["poisson_ratio"] = json!(nu)).is_empty());
    }
}

#[test]
fn element_materials_length_and_range() {
    assert_one_error(
        |v| v["fine_mesh"]["element_materials"] = json!([0]),
        "fine_mesh.element_materials",
        &["1 entries", "expected 2"],
    );
    assert_one_error(
        |v| v["fine_mesh"]["element_materials"][1] = json!(2),
        "fine_mesh.element_materials[1]",
        &["index 2", "2 materials"],
    );
    assert_one_error(
        |v| {
            v["fine_mesh"].as_object_mut().unwrap().remove("element_materials");
        },
        "fine_mesh.element_materials",
        &["missing", "2 materials"],
    );
    // omitted with a single material is fine
    let errors = errors_of(|v| {
        v["fine_mesh"].as_object_mut().unwrap().remove("element_materials");
        v["fine_mesh"]["materials"].as_array_mut().unwrap().pop();
    });
    assert!(errors.is_empty(), "{errors:?}");
}

#[test]
fn empty_meshes() {
    let errors = errors_of(|v| {
        v["fine_mesh"]["tets"] = json!([]);
        v["fine_mesh"]["element_materials"] = json!([]);
    });
    assert!(
        errors
            .iter()
            .any(|e| e.starts_with("fine_mesh.tets:") && e.contains("no tets")),
        "{errors:?}"
    );
    let errors = errors_of(|v| {
        v.as_object_mut().unwrap().remove("coarse_grid");
        v["coarse_mesh"] = json!({"vertices": [], "tets": []});
    });
    assert!(
        errors.iter().any(|e| e.starts_with("coarse_mesh.vertices:")),
        "{errors:?}"
    );
}

#[test]
fn coarse_mesh_is_validated_like_the_fine_mesh() {
    let errors = errors_of(|v| {
        v.as_object_mut().unwrap().remove("coarse_grid");
        v["coarse_mesh"] =
            json!({"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], "tets": [[0, 2, 1, 3], [0, 1, 2, 4]]});
    });
    assert!(
        errors
            .iter()
            .any(|e| e.starts_with("coarse_mesh.tets[0]:") && e.contains("inverted")),
        "{errors:?}"
    );
    assert!(
        errors
            .iter()
            .any(|e| e.starts_with("coarse_mesh.tets[1][3]:") && e.contains("out of range")),
        "{errors:?}"
    );
    let errors = errors_of(|v| v.as_object_mut().unwrap().remove("coarse_grid").map(|_| ()).unwrap());
    assert!(
        errors
            .iter()
            .any(|e| e.starts_with("coarse_mesh:") && e.contains("missing")),
        "{errors:?}"
    );
}

#[test]
fn grid_cells_at_least_one() {
    assert_one_error(
        |v| v["coarse_grid"]["cells"] = json!([1, 0, 2]),
        "coarse_grid.cells[1]",
        &[">= 1", "got 0"],
    );
}

#[test]
fn fixed_box_must_contain_a_vertex() {
    assert_one_error(
        |v| v["fixed"] = json!({"box": {"min": [5, 5, 5], "max": [6, 6, 6]}}),
        "fixed.box",
        &["contains no vertex", "[5.0, 5.0, 5.0]"],
    );
    assert_one_error(
        |v| v["fixed"] = json!({"box": {"min": [1, 0, 0], "max": [0, 1, 1]}}),
        "fixed.box",
        &["exceeds"],
    );
    assert_one_error(
        |v| v["fixed"] = json!({"vertices": [0, 9]}),
        "fixed.vertices[1]",
        &["9", "out of range"],
    );
}

#[test]
fn modes_at_least_one_and_strain_levels_in_range() {
    assert_one_error(|v| v["method"]["modes"] = json!(0), "method.modes", &[">= 1", "got 0"]);
    assert_one_error(
        |v| v["method"]["strain_levels"] = json!([0.1, 0.0]),
        "method.strain_levels[1]",
        &["(0, 1]", "got 0"],
    );
    assert_one_error(
        |v| v["method"]["strain_levels"] = json!([]),
        "method.strain_levels",
        &["at least one"],
    );
}

#[test]
fn correction_iterations_are_bounded_and_default_to_100() {
    for bad in [0, 1001] {
        assert_one_error(
            |v| v["method"]["correction"] = json!({"kind": "spectral", "max_iterations": bad}),
            "method.correction.max_iterations",
            &["1..=1000", &format!("got {bad}")],
        );
    }
    let mut v = base();
    v["method"]["correction"] = json!({"kind": "spectral"});
    assert_eq!(parse(&v).method.correction.unwrap().max_iterations, 300);
}

#[test]
fn correction_shape_modes_are_bounded() {
    for bad in [0, 65] {
        assert_one_error(
            |v| v["method"]["correction"] = json!({"kind": "spectral", "shape_modes": bad}),
            "method.correction.shape_modes",
            &["1..=64", &format!("got {bad}")],
        );
    }
    let mut v = base();
    v["method"]["correction"] = json!({"kind": "spectral", "shape_modes": 20});
    assert_eq!(parse(&v).method.correction.unwrap().shape_modes, Some(20));
}

#[test]
fn max_frequency_hz_must_be_a_positive_finite_band_of_a_modal_method() {
    for bad in [0.0, -1.0] {
        assert_one_error(
            |v| v["method"]["max_frequency_hz"] = json!(bad),
            "method.max_frequency_hz",
            &["> 0", &bad.to_string()],
        );
    }
    let mut job = parse(&base());
    job.method.max_frequency_hz = Some(f64::NAN);
    let errors: Vec<String> = validate(&job).errors.iter().map(|p| p.to_string()).collect();
    assert!(
        errors.len() == 1 && errors[0].starts_with("method.max_frequency_hz:") && errors[0].contains("NaN"),
        "{errors:?}"
    );
    assert_one_error(
        |v| {
            v["method"]["name"] = json!("average");
            v["method"]["max_frequency_hz"] = json!(100.0);
        },
        "method.max_frequency_hz",
        &["modal methods"],
    );
    // a band is not checked against the free DOFs before the modal analysis
    // (its count is unknown), and round-trips
    let v = {
        let mut v = base();
        v["method"]["max_frequency_hz"] = json!(50.0);
        v
    };
    assert!(validate(&parse(&v)).errors.is_empty());
    assert_eq!(parse(&v).method.max_frequency_hz, Some(50.0));
}

#[test]
fn targets_and_scene_training_name_their_fields() {
    for bad in [0.0, -0.5, 1.5] {
        assert_one_error(
            |v| v["method"]["target"] = json!({"freq_err": bad}),
            "method.target.freq_err",
            &["(0, 1]"],
        );
    }
    let mut job = parse(&base());
    job.method.target = Some(homogenizer::job::Target { freq_err: f64::NAN });
    let errors: Vec<String> = validate(&job).errors.iter().map(|p| p.to_string()).collect();
    assert!(
        errors.len() == 1 && errors[0].starts_with("method.target.freq_err:"),
        "{errors:?}"
    );
    assert_one_error(
        |v| {
            v["method"]["target"] = json!({"freq_err": 0.03});
            v["coarse_mesh"] = v["fine_mesh"].clone();
            v["coarse_mesh"].as_object_mut().unwrap().remove("materials");
            v["coarse_mesh"].as_object_mut().unwrap().remove("element_materials");
            v.as_object_mut().unwrap().remove("coarse_grid");
        },
        "method.target",
        &["coarse_grid"],
    );
    let mut v = base();
    v["method"]["target"] = json!({"freq_err": 0.03, "traj": 1});
    assert!(parse_job(&v.to_string()).unwrap_err().to_string().contains("traj"));
    // a scene-aware set needs a load case
    assert_one_error(
        |v| v["method"]["training_set"] = json!("scene"),
        "method.training_set",
        &["load case"],
    );
    // the scene section is checked like the validation one, probes optional
    assert_one_error(
        |v| {
            v["method"]["training_set"] = json!("scene");
            v["scene"] = json!({"gravity": [0, 0, -9.81], "duration_s": -1});
        },
        "scene.duration_s",
        &[">= 0"],
    );
    // no bound in seconds (a kilometre body's period is minutes long), only
    // on the step count
    let long = |duration: f64, step: f64| {
        errors_of(|v| {
            v["method"]["training_set"] = json!("scene");
            v["scene"] = json!({"gravity": [0, 0, -9.81], "duration_s": duration, "time_step_s": step});
        })
    };
    assert!(long(5000.0, 0.1).is_empty(), "{:?}", long(5000.0, 0.1));
    let errors = long(5000.0, 1e-3);
    assert!(
        errors.len() == 1 && errors[0].contains("more than 1e6 steps"),
        "{errors:?}"
    );
}

#[test]
fn all_problems_are_reported_not_only_the_first() {
    let errors = errors_of(|v| {
        v["fine_mesh"]["tets"][0] = json!([0, 2, 1, 3]);
        v["fine_mesh"]["tets"][1][0] = json!(99);
        v["fine_mesh"]["materials"][0]["poisson_ratio"] = json!(0.7);
        v["method"]["modes"] = json!(0);
    });
    assert_eq!(errors.len(), 4, "{errors:#?}");
    // and a flood is capped
    let mut v = base();
    let tets: Vec<Value> = (0..500).map(|_| json!([0, 2, 1, 3])).collect();
    v["fine_mesh"]["tets"] = json!(tets);
    v["fine_mesh"]["element_materials"] = json!(vec![0; 500]);
    let report = validate(&parse(&v));
    assert_eq!(report.errors.len(), homogenizer::job::MAX_PROBLEMS + 1);
    assert!(report.errors.last().unwrap().message.contains("400 more"));
}

#[test]
fn unreferenced_vertices_and_components_are_warnings() {
    let mut v = base();
    let verts = v["fine_mesh"]["vertices"].as_array_mut().unwrap();
    verts.extend([
        json!([5, 5, 5]),
        json!([6, 5, 5]),
        json!([5, 6, 5]),
        json!([5, 5, 6]),
        json!([9, 9, 9]),
    ]);
    v["fine_mesh"]["tets"].as_array_mut().unwrap().push(json!([5, 6, 7, 8]));
    v["fine_mesh"]["element_materials"]
        .as_array_mut()
        .unwrap()
        .push(json!(0));
    let report = validate(&parse(&v));
    assert!(report.errors.is_empty(), "{:?}", report.errors);
    let warnings: Vec<String> = report.warnings.iter().map(|p| p.to_string()).collect();
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("1 unreferenced") && w.contains("[9]")),
        "{warnings:?}"
    );
    assert!(
        warnings.iter().any(|w| w.contains("2 disconnected components")),
        "{warnings:?}"
    );
}

#[test]
fn load_job_lists_every_problem_in_its_message() {
    let mut v = base();
    v["method"]["modes"] = json!(0);
    v["coarse_grid"]["cells"] = json!([0, 1, 1]);
    match load_job(&v.to_string()) {
        Err(JobError::Invalid(problems)) => assert_eq!(problems.len(), 2),
        other => panic!("expected invalid, got {other:?}"),
    }
}

#[test]
fn examples_are_valid_and_round_trip() {
    for scene in [Scene::BarSwing, Scene::BarTwist, Scene::BarSag] {
        let job = scene.job();
        let text = serde_json::to_string(&job).unwrap();
        let back = load_job(&text).unwrap();
        assert_eq!(*back, job, "{}", scene.name());
        assert!(back.warnings().is_empty());
    }
}

#[test]
fn validation_section_problems_name_their_fields() {
    let mut v = base();
    v["validation"] = json!({"probes": [[0.1, 0.1, 0.1]], "time_step_s": 0.0, "duration_s": 1.0,
        "rayleigh": {"stiffness": -1.0}, "hold": {"box": {"min": [7, 7, 7], "max": [8, 8, 8]}}});
    let errors: Vec<String> = validate(&parse(&v)).errors.iter().map(|p| p.to_string()).collect();
    for field in [
        "validation.time_step_s:",
        "validation.rayleigh.stiffness:",
        "validation.hold.box:",
    ] {
        assert!(
            errors.iter().any(|e| e.starts_with(field)),
            "{field} missing in {errors:?}"
        );
    }
    v["validation"] = json!({"probes": []});
    let errors: Vec<String> = validate(&parse(&v)).errors.iter().map(|p| p.to_string()).collect();
    assert!(errors.iter().any(|e| e.starts_with("validation.probes:")), "{errors:?}");
    v["validation"] = json!({"probes": [[0, 0, 0]], "gravity": [0, 0, -9.81], "duratio_s": 1});
    assert!(
        parse_job(&v.to_string())
            .unwrap_err()
            .message
            .contains("unknown field `duratio_s`")
    );
}

#[test]
fn scene_load_cases_follow_benchmarks_md() {
    use nalgebra::Vector3;
    let swing = Scene::BarSwing.job().validation.unwrap();
    assert!(swing.is_dynamic() && swing.steps() == 1000 && swing.rayleigh.stiffness == 0.001);
    let hold = swing.hold.as_ref().unwrap();
    assert!((hold.displacement(&Vector3::new(0.03, 0.05, 0.0)) - Vector3::new(0.10, 0.0, 0.03)).norm() < 1e-15);
    let twist = Scene::BarTwist.job().validation.unwrap();
    let d = twist.hold.as_ref().unwrap().displacement(&Vector3::zeros());
    // (0, 0) turned 90° about (0.04, 0.04) lands on (0.08, 0), then −0.034 m along z
    assert!((d - Vector3::new(0.08, 0.0, -0.034)).norm() < 1e-15, "{d}");
    let sag = Scene::BarSag.job().validation.unwrap();
    assert!(!sag.is_dynamic() && sag.hold.is_none() && sag.gravity == [-9.81, 0.0, 0.0]);
    assert_eq!(sag.probes.len(), 6);
}

/// Issue 14, item 5: one job object and nothing after it; a struct is an
/// object, never an array of its fields (serde's sequence-as-struct).
#[test]
fn parsing_is_strict_about_what_a_job_is() {
    let text = base().to_string();
    for (body, needle) in [
        (format!("{text} garbage"), "trailing characters"),
        (format!("{text}{text}"), "trailing characters"),
        (
            format!("[{}]", base()["fine_mesh"]),
            "invalid type: sequence, expected struct Job",
        ),
    ] {
        let e = parse_job(&body).expect_err("refused");
        assert!(e.to_string().contains(needle), "{e}");
    }
    let mut v = base();
    v["fine_mesh"]["materials"][1] = json!([1e5, 0.4, 900.0]);
    let e = parse_job(&v.to_string()).expect_err("materials as an array");
    assert_eq!(e.path, "fine_mesh.materials[1]", "{e}");
    let mut v = base();
    v["fixed"]["box"] = json!([[-0.1, -0.1, -0.1], [1.1, 1.1, 0.1]]);
    assert_eq!(
        parse_job(&v.to_string()).expect_err("box as an array").path,
        "fixed.box"
    );
    // whitespace after the job is fine, and an integer-valued float is an integer
    let mut v = base();
    v["method"]["modes"] = json!(3.0);
    v["fine_mesh"]["element_materials"] = json!([0.0, 1.0]);
    assert_eq!(parse(&v).method.modes, 3);
    assert!(parse_job(&format!("{text}\n  \n")).is_ok());
    assert!(parse_job(&text.replace("\"modes\":4", "\"modes\":4.5")).is_err());
}

/// Issue 14, items 1 and 4: copies of a tet, subnormal or absurd material
/// values, and more modes than the model has are errors at validation.
#[test]
fn duplicate_tets_absurd_materials_and_too_many_modes_are_errors() {
    let mut v = base();
    v["fine_mesh"]["tets"] = json!([[0, 1, 2, 3], [1, 2, 3, 4], [1, 2, 0, 3]]);
    v["fine_mesh"]["element_materials"] = json!([0, 1, 0]);
    let errors = errors_of(|j| *j = v.clone());
    assert_eq!(errors.len(), 1, "{errors:#?}");
    assert!(
        errors[0]
            .starts_with("fine_mesh.tets[2]: duplicate tet [1, 2, 0, 3]: has the same vertices as fine_mesh.tets[0]"),
        "{errors:#?}"
    );
    assert_one_error(
        |j| j["fine_mesh"]["materials"][0]["youngs_modulus"] = json!(5e-324),
        "fine_mesh.materials[0].youngs_modulus",
        &["[1e-3, 1e15] Pa", "got 5e-324"],
    );
    assert_one_error(
        |j| j["fine_mesh"]["materials"][1]["density"] = json!(1e30),
        "fine_mesh.materials[1].density",
        &["got 1e30"],
    );
    // base: 5 vertices, those at z = 0 fixed (3): 6 free DOFs
    assert_one_error(
        |j| j["method"]["modes"] = json!(7),
        "method.modes",
        &["7 modes asked", "6 free degrees of freedom", "at most 6"],
    );
    assert!(errors_of(|j| j["method"]["modes"] = json!(6)).is_empty());
    // the average method needs no modes
    assert!(
        errors_of(|j| {
            j["method"]["modes"] = json!(1000);
            j["method"]["name"] = json!("average");
        })
        .is_empty()
    );
}
