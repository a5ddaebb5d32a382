//! Generates Rust from the tricky test types in `../fixtures/*.lcm` (not `recursive/`, which
//! the Rust generator rejects by design).

use std::path::{Path, PathBuf};

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
    println!("cargo::rerun-if-changed={}", dir.display());
    let generate = || -> Result<(), lcmgen::Error> {
        let files = lcmgen::lcm_files_in(&dir)?;
        for f in &files {
            println!("cargo::rerun-if-changed={}", f.display());
        }
        let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"))
            .join("lcmtypes.rs");
        lcmgen::generate_rust(&files, &out, &lcmgen::RustEmitter::new())
    };
    if let Err(e) = generate() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
