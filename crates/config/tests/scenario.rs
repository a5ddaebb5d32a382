//! The three thesis scenarios load, reproduce the thesis's positions, and bad files give
//! located errors.

use std::path::{Path, PathBuf};

use dualarm_config::{FileSet, Scenario};

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

fn load(name: &str) -> Scenario {
    let mut files = FileSet::new();
    Scenario::load(&mut files, config_dir().join("scenarios").join(name))
        .unwrap_or_else(|e| panic!("{e}"))
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn thesis_sim_has_the_thesis_positions_and_formation() {
    let s = load("thesis-sim.ron");
    assert_eq!(s.dim(), 2);
    assert_eq!(s.period, 1.0 / 5000.0);
    let p0 = s.initial_task_positions();
    let pd = s.goal_task_positions();
    for (got, want) in p0.iter().zip([0.094569, 0.572825, 0.094569, -0.572825]) {
        assert!(close(*got, want, 1e-4), "{p0:?}");
    }
    for (got, want) in pd.iter().zip([0.570624, 0.107052, 0.570624, -0.107052]) {
        assert!(close(*got, want, 1e-4), "{pd:?}");
    }
    let planner = s.planner().unwrap();
    assert_eq!(
        planner.num_relations(),
        7,
        "2 agents + 1 obstacle: table 3.1"
    );
    assert!(s.actuated.iter().all(|a| a.iter().all(|x| *x)));
}

#[test]
fn dumbo_experiments_start_where_the_thesis_starts() {
    for name in ["dumbo-exp1.ron", "dumbo-exp2.ron"] {
        let s = load(name);
        let p0 = s.initial_task_positions();
        for (got, want) in p0.iter().zip([-1.2133, 0.3230, 1.2133, 0.3230]) {
            assert!(close(*got, want, 1e-4), "{name}: {p0:?}");
        }
        assert_eq!(s.actuated_bits(0), 0b1010, "joints 2 and 4");
        assert_eq!(s.period, 0.01);
        for p in s.initial_positions.iter().chain(&s.goal_positions) {
            assert!(p.z.abs() < 1e-9, "planar task at z = 0");
        }
    }
}

#[test]
fn both_files_are_recorded_once() {
    let mut files = FileSet::new();
    Scenario::load(&mut files, config_dir().join("scenarios/dumbo-exp1.ron")).unwrap();
    Scenario::load(&mut files, config_dir().join("scenarios/dumbo-exp2.ron")).unwrap();
    let names: Vec<String> = files
        .files()
        .iter()
        .map(|f| f.path.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["dumbo-exp1.ron", "dumbo.ron", "dumbo-exp2.ron"]);
}

fn load_variant(edit: impl Fn(String) -> String) -> Result<Scenario, dualarm_config::ConfigError> {
    let dir = tempfile::tempdir().unwrap();
    let original = std::fs::read_to_string(config_dir().join("scenarios/thesis-sim.ron")).unwrap();
    let text = edit(original).replace(
        "../robots/thesis-sim.ron",
        config_dir().join("robots/thesis-sim.ron").to_str().unwrap(),
    );
    let path = dir.path().join("s.ron");
    std::fs::write(&path, text).unwrap();
    Scenario::load(&mut FileSet::new(), &path)
}

#[test]
fn planner_range_errors_name_the_scenario_key_and_line() {
    let e = load_variant(|t| t.replace("overshoot_m: 0.2", "overshoot_m: 1.5")).unwrap_err();
    assert_eq!(e.key, "planner.performance.overshoot_m", "{e}");
    assert!(e.line.is_some() && e.message.contains("1.5"), "{e}");
}

#[test]
fn shape_errors_are_located() {
    let e = load_variant(|t| t.replace("agent_radius: [0.05, 0.05]", "agent_radius: [0.05]"))
        .unwrap_err();
    assert_eq!(e.key, "agent_radius", "{e}");
    let e = load_variant(|t| t.replace("Deg([ 20, 90, -90,  20, 0, 0, 0])", "Deg([20, 90])"))
        .unwrap_err();
    assert_eq!(e.key, "goal[0]", "{e}");
    assert!(e.line.is_some());
    let e = load_variant(|t| t.replace("control_rate: 5000", "control_rate: 0")).unwrap_err();
    assert_eq!(e.key, "control_rate");
    let e = load_variant(|t| t.replace("actuated_joints: All", "actuated_joints: Joints([2, 9])"))
        .unwrap_err();
    assert_eq!(e.key, "actuated_joints");
    assert!(e.message.contains("joint 9"), "{e}");
}

#[test]
fn an_infeasible_goal_is_an_error() {
    // Goal inside the obstacle region: put the obstacle on agent 2's goal.
    let e =
        load_variant(|t| t.replace("centre: [0.2, -0.15]", "centre: [0.57, -0.107]")).unwrap_err();
    assert!(
        e.key.starts_with("goal") || e.key.starts_with("obstacles"),
        "{e}"
    );
}

#[test]
fn unknown_keys_are_rejected_with_their_line() {
    let e =
        load_variant(|t| t.replace("control_rate: 5000", "control_rate: 5000,\n    conrtol: 1"))
            .unwrap_err();
    assert!(e.message.contains("conrtol") && e.line.is_some(), "{e}");
}
