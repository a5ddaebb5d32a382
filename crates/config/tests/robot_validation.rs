//! Robot-file errors name the file, the line and the key: each test breaks one thing in a
//! copy of `config/robots/dumbo.ron`.

use std::path::{Path, PathBuf};

use dualarm_config::{ConfigError, load_robot};

fn dumbo_text() -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/robots/dumbo.ron");
    std::fs::read_to_string(path).expect("dumbo.ron is readable")
}

/// Replaces the first occurrence of `from` in the code (after the header comment) and
/// returns the new text and the 1-based line where the replacement starts.
fn edit(from: &str, to: &str) -> (String, usize) {
    let text = dumbo_text();
    let code = text.find("\n(\n").expect("the description starts with `(`");
    let at = code
        + text[code..]
            .find(from)
            .unwrap_or_else(|| panic!("`{from}` not in the file"));
    let edited = format!("{}{}{}", &text[..at], to, &text[at + from.len()..]);
    let line = text[..at].matches('\n').count() + 1;
    (edited, line)
}

fn load_text(dir: &Path, text: &str) -> Result<(), ConfigError> {
    let path = dir.join("broken.ron");
    std::fs::write(&path, text).expect("temp file");
    load_robot(&path).map(|_| ())
}

/// Loads the edited file and checks the error's file, line and key.
fn expect_error(from: &str, to: &str, key: &str, message_part: &str) -> ConfigError {
    let dir = tempfile::tempdir().expect("temp dir");
    let (text, line) = edit(from, to);
    let e = load_text(dir.path(), &text).expect_err("the edit must be rejected");
    let path = dir.path().join("broken.ron");
    assert_eq!(e.file, path, "{e}");
    assert_eq!(e.line, Some(line), "{e}");
    assert!(e.column.is_some(), "{e}");
    assert_eq!(e.key, key, "{e}");
    assert!(e.message.contains(message_part), "{e}");
    let shown = e.to_string();
    assert!(
        shown.starts_with(&format!("{}:{line}:", path.display())),
        "{shown}"
    );
    assert!(shown.contains(&format!("key `{key}`")), "{shown}");
    e
}

#[test]
fn the_unedited_copy_loads() {
    let dir = tempfile::tempdir().expect("temp dir");
    load_text(dir.path(), &dumbo_text()).expect("dumbo.ron is valid");
}

#[test]
fn unknown_key() {
    expect_error(
        "velocity_max: Deg(",
        "velocity_maxx: Deg(",
        "arms[0].limits.velocity_maxx",
        "velocity_maxx",
    );
    expect_error(
        "offset: Deg(180), d: 0.2665)",
        "offset: Deg(180), d: 0.2665, extra: 1)",
        "arms[0].joints[4].extra",
        "extra",
    );
}

#[test]
fn min_not_below_max() {
    expect_error(
        "position_min: Deg([-180, -120,",
        "position_min: Deg([-180, 130,",
        "arms[0].limits.position_min[1]",
        "below its maximum",
    );
    // Equal is not below either.
    expect_error(
        "position_min: Deg([-180, -120, -180, -120, -180, -120, -180])",
        "position_min: Deg([-180, -120, -180, -120, -180, -120, 180])",
        "arms[0].limits.position_min[6]",
        "below its maximum",
    );
}

#[test]
fn wrong_joint_count() {
    expect_error(
        "position_max: Deg([ 180,  120,  180,  120,  180,  120,  180])",
        "position_max: Deg([ 180,  120,  180,  120,  180,  120])",
        "arms[0].limits.position_max",
        "6 entries but the arm has 7 joints",
    );
    // Nine more rows in front of the seven: 16 joints.
    let many = "joints: [".to_string() + &"(alpha: Deg(0), a: 0, offset: Deg(0), d: 0),".repeat(9);
    expect_error(
        "joints: [",
        &many,
        "arms[0].joints",
        "1 to 8 joints, got 16",
    );
}

#[test]
fn non_finite_numbers() {
    expect_error("d: 0.313", "d: inf", "arms[0].joints[2].d", "finite");
    expect_error("d: 0.313", "d: NaN", "arms[0].joints[2].d", "finite");
    expect_error("a: -0.274", "a: -inf", "arms[0].base[0].a", "finite");
    expect_error(
        "velocity_max: Deg([  20,",
        "velocity_max: Deg([  inf,",
        "arms[0].limits.velocity_max[0]",
        "finite",
    );
}

#[test]
fn non_positive_speed() {
    expect_error(
        "velocity_max: Deg([  20,   20,",
        "velocity_max: Deg([  20,   0,",
        "arms[0].limits.velocity_max[1]",
        "> 0",
    );
}

#[test]
fn arm_names() {
    expect_error(
        "name: \"left_arm\"",
        "name: \"left arm\"",
        "arms[0].name",
        "not an identifier",
    );
    // Channels are upper-cased, so names must differ ignoring case.
    expect_error(
        "name: \"right_arm\"",
        "name: \"LEFT_ARM\"",
        "arms[1].name",
        "repeats arms[0]",
    );
}

#[test]
fn at_least_one_arm() {
    let dir = tempfile::tempdir().expect("temp dir");
    let e = load_text(dir.path(), "(\n    name: \"none\",\n    arms: [],\n)\n").unwrap_err();
    assert_eq!((e.key.as_str(), e.line), ("arms", Some(3)), "{e}");
}

#[test]
fn bad_file() {
    let e = load_robot("/nonexistent/robot.ron").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/robot.ron"), "{e}");
    let dir = tempfile::tempdir().expect("temp dir");
    let (text, line) = edit("tool: Rows([", "tool: Rowz([");
    let e = load_text(dir.path(), &text).unwrap_err();
    assert_eq!(
        (e.key.as_str(), e.line),
        ("arms[0].tool", Some(line)),
        "{e}"
    );
}

#[test]
fn link_values() {
    expect_error(
        "radius: 0.051)",
        "radius: 0)",
        "arms[0].links[0].radius",
        "> 0",
    );
    expect_error(
        "from: (0, 0, -0.16)",
        "from: (0, 0, inf)",
        "arms[0].links[0].from",
        "finite",
    );
    expect_error(
        "frame: Joint(3)",
        "frame: Joint(8)",
        "arms[0].links[1].frame",
        "Joint(8) does not exist: the arm has joints 1..=7",
    );
    expect_error(
        "frame: Joint(3)",
        "frame: Joint(0)",
        "arms[0].links[1].frame",
        "does not exist",
    );
    expect_error(
        "radius: 0.051)",
        "radius: 0.051, colour: 1)",
        "arms[0].links[0].colour",
        "colour",
    );
}

#[test]
fn link_names() {
    expect_error(
        "name: \"upper_arm\"",
        "name: \"shoulder\"",
        "arms[0].links[1].name",
        "repeats links[0]",
    );
    expect_error(
        "name: \"shoulder\"",
        "name: \"left shoulder\"",
        "arms[0].links[0].name",
        "not an identifier",
    );
}

#[test]
fn link_exclusions() {
    expect_error(
        "(\"left_arm.shoulder\", \"left_arm.upper_arm\")",
        "(\"left_arm.shoulder\", \"left_arm.elbow\")",
        "link_exclusions[0]",
        "`left_arm.elbow` is not a link",
    );
    expect_error(
        "(\"left_arm.shoulder\", \"left_arm.upper_arm\")",
        "(\"left_arm\", \"left_arm.upper_arm\")",
        "link_exclusions[0]",
        "`left_arm` is not a link",
    );
    expect_error(
        "(\"left_arm.shoulder\", \"left_arm.upper_arm\")",
        "(\"left_arm.shoulder\", \"left_arm.shoulder\")",
        "link_exclusions[0]",
        "excluded against itself",
    );
    // The same pair in the other order.
    expect_error(
        "(\"left_arm.upper_arm\", \"left_arm.forearm\")",
        "(\"left_arm.upper_arm\", \"left_arm.shoulder\")",
        "link_exclusions[1]",
        "repeats link_exclusions[0]",
    );
}

#[test]
fn tool_box() {
    // dumbo.ron has the earlier driver's boxes (collision_defines.h), in the same world frame.
    let (robot, _) =
        load_robot(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/robots/dumbo.ron"))
            .unwrap_or_else(|e| panic!("{e}"));
    let corners = |arm: usize| {
        let b = robot.arms()[arm].tool_box().expect("each arm has a box");
        (b.min.as_slice().to_vec(), b.max.as_slice().to_vec())
    };
    assert_eq!(corners(0), (vec![-0.6, 0.4, -0.5], vec![0.0, 0.9995, 0.5]));
    assert_eq!(corners(1), (vec![0.1, 0.4, -0.5], vec![0.6, 0.9995, 0.5]));
    let left = "tool_box: (min: (-0.6, 0.4, -0.5), max: (0.0, 0.9995, 0.5))";
    expect_error(
        left,
        "tool_box: (min: (0, 0.4, -0.5), max: (-0.6, 0.9995, 0.5))",
        "arms[0].tool_box.min",
        "x = 0 must be below max's -0.6",
    );
    expect_error(
        left,
        "tool_box: (min: (-0.6, 0.4, 0.5), max: (0, 0.9995, 0.5))",
        "arms[0].tool_box.min",
        "z = 0.5 must be below max's 0.5",
    );
    expect_error(
        left,
        "tool_box: (min: (-0.6, 0.4, -0.5), max: (0, NaN, 0.5))",
        "arms[0].tool_box",
        "finite",
    );
}
