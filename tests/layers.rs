//! The layer diagram of `src/lib.rs` holds: no module's code (doc comments aside) names a
//! module above it, and `scene` (what a game builds on) names only the simulation and the spec.
use std::collections::BTreeSet;
use std::path::Path;

/// Rank of each top-level module, lowest first, as `src/lib.rs` draws them.
fn rank(module: &str) -> Option<usize> {
    let layers: [&[&str]; 10] = [
        &["error", "timestep", "material", "cpu", "interrupt"],
        &["fixture"],
        &["sim"],
        &["measure"],
        &["procedures"],
        &["calibrate"],
        &["report"],
        &["validation"],
        &["bench", "tradeoff", "transfer"],
        &["scene"],
    ];
    layers.iter().position(|l| l.contains(&module))
}

/// The top-level modules the code of `text` names through `crate::` (comments skipped).
fn imports(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for line in text.lines() {
        let code = line.split("//").next().unwrap_or("");
        for (i, _) in code.match_indices("crate::") {
            let rest = &code[i + "crate::".len()..];
            // `crate::{a::X, b}` names each of its members.
            let group = rest
                .strip_prefix('{')
                .map(|g| g.split('}').next().unwrap_or(""));
            let heads: Vec<&str> = match group {
                Some(g) => g.split(',').map(str::trim).collect(),
                None => vec![rest],
            };
            for head in heads {
                let name: String = head
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if rank(&name).is_some() {
                    out.insert(name);
                }
            }
        }
    }
    out
}

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("src is readable") {
        let path = entry.expect("entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn no_module_imports_a_layer_above_it() {
    let src = Path::new("src");
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let mut checked = 0;
    let mut wrong = Vec::new();
    for path in &files {
        let rel = path.strip_prefix(src).expect("under src");
        let first = rel.components().next().expect("a path");
        let module = first
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_string();
        // The binary and the library root sit above every layer.
        let Some(own) = rank(&module) else { continue };
        let text = std::fs::read_to_string(path).expect("readable");
        for target in imports(&text) {
            let above = rank(&target).is_some_and(|r| r > own);
            let scene_leak =
                module == "scene" && !["sim", "material", "error"].contains(&target.as_str());
            if above || scene_leak {
                wrong.push(format!("{} imports crate::{target}", rel.display()));
            }
        }
        checked += 1;
    }
    assert!(checked > 40, "only {checked} files read");
    assert!(wrong.is_empty(), "layers broken:\n{}", wrong.join("\n"));
}

#[test]
fn the_check_sees_an_upward_import() {
    let text = "use crate::sim::World;\n// crate::report in a comment\n/// [`crate::calibrate`]\n";
    let found = imports(text);
    assert_eq!(
        found.into_iter().collect::<Vec<_>>(),
        vec!["sim".to_string()]
    );
}
