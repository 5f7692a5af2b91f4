//! The layering of the workspace, as the compiler sees it.
//!
//! - No pure library (the wire contract, the platform, the stage libraries,
//!   the simulated hardware's library, the recorder's join, the launch-file
//!   schema, the lockstep simulator) depends on `runtime` or
//!   iceoryx2: `cargo tree -e normal -p <library>` shows neither.
//! - No module of any crate of the workspace imports, through `crate::`,
//!   a module that imports it back (directly or around a longer circle).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The libraries that must stay free of IPC.
const PURE: &[&str] = &[
    "shared-types",
    "platform",
    "sensor",
    "estimator",
    "controller",
    "allocator",
    "sim-hardware",
    "recorder",
    "launch-config",
    "launch-lockstep",
];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the workspace")
        .to_path_buf()
}

fn cargo() -> String {
    std::env::var("CARGO").unwrap_or_else(|_| "cargo".into())
}

/// The package names in the normal dependency tree of `package`.
fn normal_deps(package: &str) -> BTreeSet<String> {
    let out = Command::new(cargo())
        .args([
            "tree",
            "--offline",
            "-e",
            "normal",
            "--prefix",
            "none",
            "-p",
            package,
        ])
        .arg("--manifest-path")
        .arg(root().join("Cargo.toml"))
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree -p {package} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect()
}

#[test]
fn no_pure_library_depends_on_runtime_or_iceoryx2() {
    for p in PURE {
        let deps = normal_deps(p);
        assert!(deps.contains(*p), "cargo tree -p {p} lists {p} itself");
        let bad: Vec<&String> = deps
            .iter()
            .filter(|d| *d == "runtime" || d.starts_with("iceoryx2"))
            .collect();
        assert!(bad.is_empty(), "{p} depends on {bad:?}");
    }
}

#[test]
fn the_process_crates_do_link_runtime() {
    // The check above can fail: the process of the same folder links it.
    let deps = normal_deps("stillwater-sensor");
    assert!(deps.contains("runtime") && deps.contains("iceoryx2"));
}

/// Every `src/` folder of the workspace's crates.
fn crate_sources(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name();
        if !p.is_dir() || name == "target" || name.to_string_lossy().starts_with('.') {
            continue;
        }
        if p.join("Cargo.toml").is_file() && p.join("src").is_dir() {
            out.push(p.join("src"));
        }
        crate_sources(&p, out);
    }
}

/// The top-level module a file of `src` belongs to (`a` for `src/a.rs` and
/// `src/a/b.rs`), `None` for the crate root and binaries.
fn module_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).ok()?;
    let first = rel.components().next()?.as_os_str().to_string_lossy();
    let m = first.trim_end_matches(".rs").to_string();
    (!["lib", "main", "bin"].contains(&m.as_str())).then_some(m)
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The modules that module `m` reaches through `crate::`.
fn module_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let modules: BTreeSet<String> = files.iter().filter_map(|f| module_of(src, f)).collect();
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in &files {
        let Some(m) = module_of(src, f) else { continue };
        let text = std::fs::read_to_string(f).unwrap_or_default();
        // Test modules may reach anything: they are leaves of the crate.
        let text = text.split("#[cfg(test)]").next().unwrap_or_default();
        // Comments (doc links among them) import nothing.
        let text: String = text
            .lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n");
        let edges = g.entry(m.clone()).or_default();
        for (i, _) in text.match_indices("crate::") {
            let rest = &text[i + "crate::".len()..];
            let mut targets = Vec::new();
            if let Some(inner) = rest.strip_prefix('{') {
                // `crate::{a, b::c}`
                let inner = &inner[..inner.find('}').unwrap_or(inner.len())];
                targets.extend(
                    inner
                        .split(',')
                        .map(|t| t.trim().split("::").next().unwrap_or("")),
                );
            } else {
                let end = rest
                    .find(|c: char| !(c.is_alphanumeric() || c == '_'))
                    .unwrap_or(rest.len());
                targets.push(&rest[..end]);
            }
            for t in targets {
                if t != m && modules.contains(t) {
                    edges.insert(t.to_string());
                }
            }
        }
    }
    g
}

fn find_cycle(g: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        n: &str,
        g: &BTreeMap<String, BTreeSet<String>>,
        stack: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(i) = stack.iter().position(|s| s == n) {
            let mut c = stack[i..].to_vec();
            c.push(n.to_string());
            return Some(c);
        }
        if done.contains(n) {
            return None;
        }
        stack.push(n.to_string());
        for next in g.get(n).into_iter().flatten() {
            if let Some(c) = visit(next, g, stack, done) {
                return Some(c);
            }
        }
        stack.pop();
        done.insert(n.to_string());
        None
    }
    let mut done = BTreeSet::new();
    for n in g.keys() {
        if let Some(c) = visit(n, g, &mut Vec::new(), &mut done) {
            return Some(c);
        }
    }
    None
}

#[test]
fn no_module_imports_in_a_circle() {
    let mut srcs = Vec::new();
    crate_sources(&root(), &mut srcs);
    assert!(srcs.len() >= 10, "found the crates: {srcs:?}");
    for src in srcs {
        let g = module_graph(&src);
        if let Some(c) = find_cycle(&g) {
            panic!(
                "{}: modules import each other in a circle: {}",
                src.display(),
                c.join(" → ")
            );
        }
    }
}

#[test]
fn the_cycle_finder_finds_a_cycle() {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    g.entry("a".into()).or_default().insert("b".into());
    g.entry("b".into()).or_default().insert("c".into());
    assert!(find_cycle(&g).is_none());
    g.entry("c".into()).or_default().insert("a".into());
    assert_eq!(find_cycle(&g).unwrap(), ["a", "b", "c", "a"]);
}
