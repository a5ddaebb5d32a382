//! Finds liblcm with pkg-config (which also brings glib's include paths) and runs bindgen
//! over lcm.h and eventlog.h only: lcm_coretypes.h is all static inline and not needed.

use std::env;
use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=wrapper.h");
    let lib = pkg_config::Config::new().atleast_version("1.3").probe("lcm").unwrap_or_else(|e| {
        panic!(
            "liblcm not found via pkg-config ({e}).\n\
             Install it: apt-get install liblcm-dev libglib2.0-dev pkg-config (lcm.pc requires glib-2.0)"
        )
    });
    let mut builder = bindgen::Builder::default()
        .header("wrapper.h")
        .allowlist_function("lcm_.*")
        .allowlist_type("lcm_.*")
        .allowlist_var("LCM_.*")
        .derive_default(true)
        .layout_tests(false)
        .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()));
    for path in &lib.include_paths {
        builder = builder.clang_arg(format!("-I{}", path.display()));
    }
    let bindings = builder
        .generate()
        .expect("bindgen failed on lcm.h/eventlog.h (is libclang-dev installed?)");
    let out = PathBuf::from(env::var("OUT_DIR").expect("OUT_DIR set by cargo"));
    bindings
        .write_to_file(out.join("bindings.rs"))
        .expect("write bindings.rs");
}
