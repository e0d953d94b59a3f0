// Shared by every package whose binaries link libtorch (each lists torch-sys as a direct
// dependency so that Cargo hands it DEP_TCH_LIBTORCH_LIB; the `huge` binary's build script,
// actors/cli/build.rs, calls this one). torch-sys itself emits no rpath:
// without this, binaries would need LD_LIBRARY_PATH to start.
pub fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    if let Ok(lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
    }
    // `cuda` feature: force libtorch_cuda in, or --as-needed drops it and tch never sees the GPU.
    // Off by default: it costs about 400 MB of resident memory per process.
    if std::env::var_os("CARGO_FEATURE_CUDA").is_some() {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
        println!("cargo:rustc-link-arg=-ltorch_cuda");
        println!("cargo:rustc-link-arg=-Wl,--as-needed");
    }
}
