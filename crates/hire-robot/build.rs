//! Builds the Flexiv C-ABI shim (feature `flexiv`, against the RDK in `FLEXIV_RDK_DIR`) or its C
//! test double (feature `flexiv-test-double`). Without either feature nothing is compiled.

use std::env;
use std::path::{Path, PathBuf};

const INSTALL_HELP: &str = "\
hire-robot: feature `flexiv` needs the Flexiv RDK v2.x C++ library, found through FLEXIV_RDK_DIR.

Install it (Linux x86_64/aarch64, see https://github.com/flexivrobotics/flexiv_rdk, README \"Install the C++ library\"):
    git clone --branch v2.0 https://github.com/flexivrobotics/flexiv_rdk.git && cd flexiv_rdk/thirdparty
    bash build_and_install_dependencies.sh ~/rdk_install
    cd .. && mkdir build && cd build && cmake .. -DCMAKE_INSTALL_PREFIX=~/rdk_install && cmake --build . --target install
then build with
    FLEXIV_RDK_DIR=~/rdk_install cargo build -p hire-robot --features flexiv

FLEXIV_RDK_DIR must contain include/flexiv/rdk/robot.hpp and lib/libflexiv_rdk.a.
(To run the Rust side without a robot or the RDK, use `--features flexiv-test-double`.)";

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=shim");
    println!("cargo:rerun-if-env-changed=FLEXIV_RDK_DIR");
    println!("cargo:rerun-if-env-changed=FLEXIV_RDK_EXTRA_LIBS");
    let real = env::var_os("CARGO_FEATURE_FLEXIV").is_some();
    let double = env::var_os("CARGO_FEATURE_FLEXIV_TEST_DOUBLE").is_some();
    if real && double {
        fail("hire-robot: features `flexiv` and `flexiv-test-double` are exclusive: pick one.");
    }
    if real {
        build_real();
    } else if double {
        cc::Build::new()
            .file("shim/hire_flexiv_double.c")
            .include("shim")
            .std("c11")
            .warnings(true)
            .compile("hire_flexiv_double");
    }
}

fn fail(msg: &str) -> ! {
    eprintln!("\n{msg}\n");
    println!("cargo:warning={}", msg.lines().next().unwrap_or(msg));
    std::process::exit(1);
}

fn build_real() {
    let Some(dir) = env::var_os("FLEXIV_RDK_DIR").map(PathBuf::from) else {
        fail(&format!("FLEXIV_RDK_DIR is not set.\n\n{INSTALL_HELP}"));
    };
    let include = dir.join("include");
    if !include.join("flexiv/rdk/robot.hpp").is_file() {
        fail(&format!(
            "FLEXIV_RDK_DIR={} has no include/flexiv/rdk/robot.hpp.\n\n{INSTALL_HELP}",
            dir.display()
        ));
    }
    let lib = dir.join("lib");
    let mut b = cc::Build::new();
    b.cpp(true)
        .std("c++17")
        .file("shim/hire_flexiv_shim.cpp")
        .include("shim")
        .include(&include);
    let eigen = include.join("eigen3");
    if eigen.is_dir() {
        b.include(eigen);
    }
    b.compile("hire_flexiv_shim");
    println!("cargo:rustc-link-search=native={}", lib.display());
    if !has_lib(&lib, "flexiv_rdk") {
        fail(&format!(
            "FLEXIV_RDK_DIR={} has no lib/libflexiv_rdk.a.\n\n{INSTALL_HELP}",
            dir.display()
        ));
    }
    println!("cargo:rustc-link-lib=static=flexiv_rdk");
    // The RDK's own dependencies, installed to the same prefix by build_and_install_dependencies.sh.
    for name in [
        "fastdds",
        "fastcdr",
        "RBDynParsers",
        "RBDyn",
        "spdlog",
        "tinyxml2",
        "yaml-cpp",
    ] {
        if has_lib(&lib, name) {
            println!("cargo:rustc-link-lib={name}");
        }
    }
    if let Ok(extra) = env::var("FLEXIV_RDK_EXTRA_LIBS") {
        for name in extra.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            println!("cargo:rustc-link-lib={name}");
        }
    }
    println!("cargo:rustc-link-lib=stdc++");
    println!("cargo:rustc-link-lib=pthread");
}

fn has_lib(dir: &Path, name: &str) -> bool {
    ["a", "so", "dylib"]
        .iter()
        .any(|ext| dir.join(format!("lib{name}.{ext}")).is_file())
}
