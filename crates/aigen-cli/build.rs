//! With the `model` feature the binary links libtorch dynamically: record libtorch's folder as
//! an rpath so `target/release/aigen` runs without LD_LIBRARY_PATH. The folder comes from
//! torch-sys (`DEP_TCH_LIBTORCH_LIB`) or, failing that, `AIGEN_LIBTORCH_LIB` (scripts/dev.sh).
//! With `cuda`, libtorch_cuda is linked explicitly: nothing references its symbols directly, so
//! `--as-needed` would otherwise drop it and libtorch would report no CUDA device.

fn main() {
    println!("cargo:rerun-if-env-changed=AIGEN_LIBTORCH_LIB");
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if std::env::var_os("CARGO_FEATURE_MODEL").is_none() {
        return;
    }
    let lib = std::env::var("DEP_TCH_LIBTORCH_LIB")
        .ok()
        .or_else(|| std::env::var("AIGEN_LIBTORCH_LIB").ok());
    match lib {
        Some(lib) => println!("cargo:rustc-link-arg-bins=-Wl,-rpath,{lib}"),
        None => {
            println!("cargo:warning=libtorch folder unknown: the binary will need LD_LIBRARY_PATH")
        }
    }
    if std::env::var_os("CARGO_FEATURE_CUDA").is_some() {
        println!("cargo:rustc-link-arg-bins=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
    }
}
