//! Links the system OpenBLAS, which also carries LAPACK (Debian/Ubuntu: `libopenblas-dev`).
fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rustc-link-lib=dylib=openblas");
}
