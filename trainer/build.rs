//! Links the trainer against the libtorch of the PyTorch wheel that torch-sys
//! found (LIBTORCH_USE_PYTORCH): the libraries must be linked even where no
//! symbol seems needed (CUDA registers itself at load time), and the binary must
//! find them at run time without LD_LIBRARY_PATH.

fn main() {
    let Ok(lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") else {
        println!("cargo:warning=torch-sys reported no libtorch directory; the trainer may not run");
        return;
    };
    println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
    println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
    println!("cargo:rustc-link-arg=-L{lib}");
    for name in ["torch_cpu", "torch", "c10"] {
        println!("cargo:rustc-link-arg=-l{name}");
    }
    // Present in the CUDA wheel (which also runs without a GPU).
    if std::path::Path::new(&lib).join("libtorch_cuda.so").exists() {
        println!("cargo:rustc-link-arg=-ltorch_cuda");
    }
    println!("cargo:rustc-link-arg=-Wl,--as-needed");
    // Targets that use no tch symbol (a test that only runs the binary) still
    // link libtorch above, which needs the C++ runtime.
    println!("cargo:rustc-link-arg=-lstdc++");
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
}
