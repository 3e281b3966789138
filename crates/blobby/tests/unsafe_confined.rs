//! `unsafe` code lives in one module, `blobby::hw` (issue 22): the workspace denies
//! `unsafe_code`, and this test fails if any other file of the workspace's crates allows it or
//! holds an `unsafe` block, function or impl.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            if !p.ends_with("target") {
                rust_files(&p, out);
            }
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// `line` with the text of its string literals left out (escapes are not followed: enough for
/// the words looked for).
fn without_strings(line: &str) -> String {
    let mut out = String::new();
    let mut inside = false;
    for c in line.chars() {
        if c == '"' {
            inside = !inside;
        } else if !inside {
            out.push(c);
        }
    }
    out
}

#[test]
fn unsafe_code_is_only_in_the_hw_module() {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let hw = crates.join("blobby/src/hw");
    let lib = crates.join("blobby/src/lib.rs");
    let mut files = Vec::new();
    rust_files(crates, &mut files);
    assert!(files.len() > 50, "found only {} files", files.len());
    let mut offences = Vec::new();
    let mut allowed_at_lib = 0;
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for (n, line) in text.lines().enumerate() {
            let code = without_strings(line.split("//").next().unwrap_or(""));
            let allows = code.contains("allow(unsafe_code)");
            let unsafe_word = code
                .split(|c: char| !(c.is_alphanumeric() || c == '_'))
                .any(|w| w == "unsafe");
            if f == &lib && allows {
                allowed_at_lib += 1;
                let next = text.lines().nth(n + 1).unwrap_or("");
                assert_eq!(
                    next.trim(),
                    "mod hw;",
                    "lib.rs allows unsafe code for {next:?}"
                );
                continue;
            }
            if (allows || unsafe_word) && !f.starts_with(&hw) {
                offences.push(format!("{}:{}: {}", f.display(), n + 1, line.trim()));
            }
        }
    }
    assert_eq!(
        allowed_at_lib, 1,
        "lib.rs should allow unsafe code for `mod hw` only"
    );
    assert!(
        offences.is_empty(),
        "unsafe code outside blobby::hw:\n{}",
        offences.join("\n")
    );
}
