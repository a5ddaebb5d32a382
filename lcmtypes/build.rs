//! Generates the Rust message types from every `lcmtypes/*.lcm` into `$OUT_DIR/lcmtypes.rs`.

use std::path::{Path, PathBuf};

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    // The folder itself, so that adding or removing a .lcm file reruns the build script.
    println!("cargo::rerun-if-changed={}", dir.display());
    let files = match lcmgen::lcm_files_in(dir) {
        Ok(files) => files,
        Err(e) => fail(&e),
    };
    for f in &files {
        println!("cargo::rerun-if-changed={}", f.display());
    }
    let out =
        PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR")).join("lcmtypes.rs");
    if let Err(e) = lcmgen::generate_rust(&files, &out, &lcmgen::RustEmitter::new()) {
        fail(&e);
    }
}

fn fail(e: &lcmgen::Error) -> ! {
    // Cargo shows a failed build script's stderr: the error with its file:line:column.
    eprintln!("error: {e}");
    std::process::exit(1);
}
