//! The `huge` binary's build: libtorch's rpath, as for every package that links it, and the
//! version of the code it is built from, which every run records in its `summary.json`
//! (`HUGE_CODE_VERSION`: the git commit, with `+modified` when the code differed from it).

#[path = "../../shared/learn/build.rs"]
mod libtorch_rpath;

use std::path::Path;
use std::process::Command;

/// What the version covers: the code and its lock file (not docs, configs or runs).
const CODE: &[&str] = &[
    "actors",
    "shared",
    "tests",
    "benches",
    "Cargo.toml",
    "Cargo.lock",
];

fn main() {
    libtorch_rpath::main();
    let root = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    let root = Path::new(&root);
    let git = |args: &[&str]| -> Option<String> {
        let out = Command::new("git")
            .args(args)
            .current_dir(root)
            .output()
            .ok()?;
        out.status
            .success()
            .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
    };
    let version = match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(commit) => {
            let mut status = vec!["status", "--porcelain", "--"];
            status.extend_from_slice(CODE);
            match git(&status) {
                Some(changes) if !changes.is_empty() => format!("{commit}+modified"),
                _ => commit,
            }
        }
        None => "unknown (not built from a git checkout)".to_owned(),
    };
    println!("cargo:rustc-env=HUGE_CODE_VERSION={version}");
    // Again after a commit or a checkout (the HEAD's log changes) or an edit of the code.
    // (A path that does not exist would rebuild every time.)
    if let Some(git_dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        for file in ["logs/HEAD", "HEAD"] {
            let path = Path::new(&git_dir).join(file);
            if path.exists() {
                println!("cargo:rerun-if-changed={}", path.display());
            }
        }
    }
    for path in CODE {
        println!("cargo:rerun-if-changed={}", root.join(path).display());
    }
}
