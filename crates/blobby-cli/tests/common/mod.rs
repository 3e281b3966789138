//! Helpers shared by the binary's end-to-end tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn blobby(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_blobby"))
        .args(args)
        .output()
        .expect("run blobby")
}

/// A scratch directory, removed when dropped.
pub struct TempDir(pub PathBuf);

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn tmpdir(name: &str) -> TempDir {
    let d = std::env::temp_dir().join(format!("blobby-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

pub fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs `args` (with `-o OUT` appended) and expects exit status 2, a message containing each
/// of `needles`, and no output file.
pub fn expect_bad_input(dir: &Path, args: &[&str], needles: &[&str]) {
    let out = dir.join("out.ply");
    let mut a: Vec<&str> = args.to_vec();
    let o = out.to_str().unwrap();
    a.extend(["-o", o]);
    let r = blobby(&a);
    let msg = stderr(&r);
    assert_eq!(r.status.code(), Some(2), "{args:?}: {msg}");
    for n in needles {
        assert!(msg.contains(n), "{args:?}: message {msg:?} lacks {n:?}");
    }
    assert!(!msg.contains("panicked"), "{msg}");
    assert!(!out.exists(), "{args:?} left an output file");
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("out.ply"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

pub fn write(dir: &Path, name: &str, text: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_owned()
}
