//! Only `src/store` touches stored bytes: the service and the job layer open, list and delete no file,
//! so moving the data directory to another object store changes nothing outside `src/store`.

use std::path::Path;

/// File-system calls that would reach the data directory around the object store.
const FORBIDDEN: [&str; 9] = [
    "std::fs",
    "tokio::fs",
    "fs::File",
    "File::open",
    "File::create",
    "remove_file",
    "remove_dir",
    "read_dir",
    "rename(",
];

/// The lines that may stay, each for a reason that is not stored bytes.
const ALLOWED: [(&str, &str); 2] = [
    // The API key file named on the command line.
    ("src/service/config.rs", "std::fs::read_to_string(path)"),
    // The data folder itself must exist before the database is opened in it.
    ("src/service/mod.rs", "std::fs::create_dir_all(&config.data_dir)"),
];

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The lines of `text` before its unit tests, which may use files freely.
fn code_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .take_while(|(_, l)| !l.trim_start().starts_with("#[cfg(test)]"))
}

fn violations(root: &Path) -> Vec<String> {
    let mut files = Vec::new();
    for dir in ["src/service", "src/jobs"] {
        rust_files(&root.join(dir), &mut files);
    }
    files.push(root.join("src/main.rs"));
    let mut found = Vec::new();
    for file in files {
        let rel = file
            .strip_prefix(root)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        let text = std::fs::read_to_string(&file).unwrap();
        for (n, line) in code_lines(&text) {
            let allowed = ALLOWED.iter().any(|(f, l)| *f == rel && line.contains(l));
            if !allowed && FORBIDDEN.iter().any(|f| line.contains(f)) {
                found.push(format!("{rel}:{}: {}", n + 1, line.trim()));
            }
        }
    }
    found
}

#[test]
fn only_the_store_touches_stored_files() {
    let found = violations(Path::new(env!("CARGO_MANIFEST_DIR")));
    assert!(
        found.is_empty(),
        "file access outside src/store:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_check_sees_a_file_access() {
    let dir = tempfile::tempdir().unwrap();
    for sub in ["src/service", "src/jobs"] {
        std::fs::create_dir_all(dir.path().join(sub)).unwrap();
    }
    std::fs::write(dir.path().join("src/main.rs"), "fn main() {}\n").unwrap();
    std::fs::write(
        dir.path().join("src/jobs/worker.rs"),
        "fn f(p: &Path) {\n    let _ = std::fs::remove_dir_all(p);\n}\n#[cfg(test)]\nmod tests { use std::fs; }\n",
    )
    .unwrap();
    assert_eq!(
        violations(dir.path()),
        ["src/jobs/worker.rs:2: let _ = std::fs::remove_dir_all(p);"]
    );
}
