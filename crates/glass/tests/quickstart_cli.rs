//! The README's quickstart, run as written: the `bash` block after `<!-- quickstart -->` in
//! README.md goes through `bash -euo pipefail` in a temporary folder that stands for the
//! repository root (`crates/` linked into it, `GLASS_SHARED_DIR` set to the shared/ folder the
//! tests use), with its `glass() { ... }` line replaced by one that calls this build's binary.
//! Every command must exit 0, and every file its `glass` lines say they write must be there.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The repository root (this crate is `crates/glass`).
fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .expect("the repository root")
}

/// The commands of the fenced `bash` block that follows the `<!-- quickstart -->` marker, one
/// per line.
fn quickstart_block(readme: &str) -> Vec<String> {
    let after = readme
        .split_once("<!-- quickstart -->")
        .expect("README.md marks its quickstart with <!-- quickstart -->")
        .1;
    let mut lines = after.lines().skip_while(|l| l.trim().is_empty());
    assert_eq!(
        lines.next().map(str::trim),
        Some("```bash"),
        "a ```bash block follows <!-- quickstart -->"
    );
    // A command continued with a trailing backslash is one line here, as bash reads it.
    let mut block: Vec<String> = Vec::new();
    let mut continued = false;
    for line in lines.take_while(|l| l.trim() != "```") {
        let (text, continues) = match line.trim_end().strip_suffix('\\') {
            Some(head) => (head, true),
            None => (line, false),
        };
        match block.last_mut() {
            Some(last) if continued => last.push_str(&format!(" {}", text.trim())),
            _ => block.push(text.to_string()),
        }
        continued = continues;
    }
    assert!(!block.is_empty(), "the quickstart block is empty");
    block
}

/// The value of `flag` in a command line's whitespace-separated words.
fn flag_value<'a>(words: &[&'a str], flag: &str) -> Option<&'a str> {
    words
        .iter()
        .position(|w| *w == flag)
        .and_then(|i| words.get(i + 1).copied())
}

/// What each `glass` line of the block says it writes, relative to the repository root.
fn promised_files(block: &[String]) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for line in block {
        let words: Vec<&str> = line.split('#').next().unwrap().split_whitespace().collect();
        if words.first() != Some(&"glass") || words.get(1) == Some(&"()") {
            continue;
        }
        let out = flag_value(&words, "--out").map(PathBuf::from);
        match words.get(1).copied() {
            Some("prepare") => {
                let out = out.expect("glass prepare --out");
                files.push(out.join("metadata/train.pkl"));
                files.push(out.join("metadata/test.pkl"));
                files.push(out.join("manifest.json"));
            }
            Some("register") => {
                let out = out.unwrap_or_else(|| PathBuf::from("glass-register"));
                files.push(out.join("matches.png"));
                files.push(out.join("projection.png"));
            }
            Some("train") => {
                let out = out.expect("glass train --out");
                // curves.png needs two epochs; the quickstart trains one.
                files.push(out.join("last.safetensors"));
                files.push(out.join("log.csv"));
            }
            _ => {}
        }
        if let Some(json) = flag_value(&words, "--json") {
            files.push(PathBuf::from(json));
        }
        // Inputs the block made itself must exist too (the cloud register reads).
        if let Some(cloud) = flag_value(&words, "--cloud").filter(|c| !c.contains('$')) {
            files.push(PathBuf::from(cloud));
        }
    }
    files
}

#[test]
fn the_readme_quickstart_runs_as_written() {
    let root = repo_root();
    let readme = std::fs::read_to_string(root.join("README.md")).expect("README.md");
    let block = quickstart_block(&readme);
    for command in [
        "glass prepare",
        "glass register",
        "glass eval",
        "glass train",
    ] {
        assert!(
            block.iter().any(|l| l.starts_with(command)),
            "the quickstart runs `{command}`"
        );
    }
    let definitions = block.iter().filter(|l| l.starts_with("glass() ")).count();
    assert_eq!(
        definitions, 1,
        "the quickstart defines how `glass` is called, once: `glass() {{ ... }}`"
    );
    let script: String = std::iter::once("set -x".to_string())
        .chain(block.iter().map(|l| {
            if l.starts_with("glass() ") {
                r#"glass() { "$GLASS_BIN" "$@"; }"#.to_string()
            } else {
                l.clone()
            }
        }))
        .collect::<Vec<_>>()
        .join("\n");

    // A folder that stands for the repository root: the paths of the block resolve as they
    // do from a fresh clone, and what the block writes stays out of the source tree.
    let dir = tempfile::tempdir().unwrap();
    std::os::unix::fs::symlink(root.join("crates"), dir.path().join("crates")).unwrap();
    let shared = glass_testkit::shared_dir();
    let started = std::time::Instant::now();
    let out = Command::new("bash")
        .args(["-euo", "pipefail", "-c", &script])
        .current_dir(dir.path())
        .env("GLASS_BIN", env!("CARGO_BIN_EXE_glass"))
        .env("GLASS_SHARED_DIR", &shared)
        .output()
        .expect("bash runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!(
        "quickstart: exit {:?} in {:.1} s\n{stdout}",
        out.status.code(),
        started.elapsed().as_secs_f64()
    );
    assert!(
        out.status.success(),
        "the quickstart failed\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );

    let files = promised_files(&block);
    assert!(files.len() >= 8, "files promised: {files:?}");
    for file in &files {
        let path = dir.path().join(file);
        let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        assert!(size > 0, "{} is missing or empty", file.display());
    }
    // The registration printed a pose.
    assert!(
        stdout.contains("inliers"),
        "glass register reported no inliers:\n{stdout}"
    );
}
