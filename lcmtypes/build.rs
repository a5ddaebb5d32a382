//! Generates the Rust message types from every `lcmtypes/*.lcm` into `$OUT_DIR/lcmtypes.rs`,
//! and the fingerprints of the previous message sets (`lcmtypes/legacy/*.lcm`, before stack
//! ids, `lcmtypes/legacy/before-clearance/*.lcm`, RESOLUTION_STATUS before link distances, and
//! `lcmtypes/legacy/before-hosts/*.lcm`, LAUNCH_CONFIG before its `host`)
//! into `$OUT_DIR/legacy.rs`: fingerprints only, so that a tool can name an old-format message
//! instead of calling it unknown.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out_dir = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    // The folders themselves, so that adding or removing a .lcm file reruns the build script.
    let legacy_dirs = [
        dir.join("legacy"),
        dir.join("legacy").join("before-clearance"),
        dir.join("legacy").join("before-hosts"),
    ];
    println!("cargo::rerun-if-changed={}", dir.display());
    for d in &legacy_dirs {
        println!("cargo::rerun-if-changed={}", d.display());
    }
    let files = lcm_files(dir);
    if let Err(e) = lcmgen::generate_rust(
        &files,
        &out_dir.join("lcmtypes.rs"),
        &lcmgen::RustEmitter::new(),
    ) {
        fail(&e);
    }
    let current = lcmgen::Schema::from_files(&files).unwrap_or_else(|e| fail(&e));
    let now: Vec<u64> = (0..current.structs().len())
        .map(|i| current.fingerprint(i))
        .collect();
    let mut code = String::from(
        "/// `(fingerprint, type name)` of every type of the older message sets (before stack ids,\n\
         /// before link clearance, before hosts) whose fingerprint no current type has.\n\
         pub const OLDER_FORMAT: &[(u64, &str)] = &[\n",
    );
    let mut listed = Vec::new();
    for d in &legacy_dirs {
        let old = lcmgen::Schema::from_files(&lcm_files(d)).unwrap_or_else(|e| fail(&e));
        for (i, s) in old.structs().iter().enumerate() {
            let fingerprint = old.fingerprint(i);
            if !now.contains(&fingerprint) && !listed.contains(&fingerprint) {
                listed.push(fingerprint);
                let _ = writeln!(code, "    ({fingerprint:#018x}, {:?}),", s.name.to_string());
            }
        }
    }
    code.push_str("];\n");
    let target = out_dir.join("legacy.rs");
    if std::fs::read_to_string(&target).is_ok_and(|t| t == code) {
        return;
    }
    if let Err(e) = std::fs::write(&target, code) {
        eprintln!("error: writing {}: {e}", target.display());
        std::process::exit(1);
    }
}

fn lcm_files(dir: &Path) -> Vec<PathBuf> {
    let files = lcmgen::lcm_files_in(dir).unwrap_or_else(|e| fail(&e));
    for f in &files {
        println!("cargo::rerun-if-changed={}", f.display());
    }
    files
}

fn fail(e: &lcmgen::Error) -> ! {
    // Cargo shows a failed build script's stderr: the error with its file:line:column.
    eprintln!("error: {e}");
    std::process::exit(1);
}
