//! The import graph between the library's rooms, read from the `crate::…` paths of `src/`:
//! no room imports the optimiser, the objective or the binary's `cli/` from below, the physics
//! imports nothing from `config` (the conversions live on the config side, in
//! `src/config/build.rs`), and no new arrow appears.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

const ROOMS: [&str; 8] = [
    "model",
    "control",
    "sim",
    "objective",
    "ga",
    "config",
    "fit",
    "cli",
];

/// Every `crate::<room>` a file of `room` names, by room.
fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for room in ROOMS {
        let dir = src.join(room);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .map(|rd| rd.filter_map(|e| e.ok()).map(|e| e.path()).collect())
            .unwrap_or_default();
        files.retain(|p| p.extension().is_some_and(|e| e == "rs"));
        let edges = g.entry(room.to_string()).or_default();
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            for part in text.split("crate::").skip(1) {
                let name: String = part
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                if ROOMS.contains(&name.as_str()) && name != room {
                    edges.insert(name);
                }
            }
            // the binary's modules reach the library as `mrtune::…`
            if room == "cli" {
                for part in text.split("mrtune::").skip(1) {
                    let name: String = part
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                        .collect();
                    if ROOMS.contains(&name.as_str()) {
                        edges.insert(name);
                    }
                }
            }
        }
    }
    g
}

#[test]
fn the_rooms_import_one_way() {
    let g = graph();
    assert!(
        g["model"].len() + g["sim"].len() > 0,
        "the scan found the rooms"
    );
    // the physics knows nothing of the serde layer that describes it
    for low in ["model", "control", "sim"] {
        assert!(
            !g[low].contains("config"),
            "src/{low}/ imports crate::config: put the conversion in src/config/build.rs"
        );
    }
    // nothing below imports the optimiser, the objective, the fits or the binary
    for low in ["model", "control", "sim", "config"] {
        for high in ["ga", "objective", "fit", "cli"] {
            assert!(
                !g[low].contains(high),
                "src/{low}/ imports crate::{high}: the physics and the configs sit below it"
            );
        }
    }
    // the optimiser knows nothing of the problem it solves
    assert!(g["ga"].is_empty(), "src/ga/ imports {:?}", g["ga"]);
    // no library room imports the binary's cli/
    for room in ROOMS.iter().filter(|r| **r != "cli") {
        assert!(!g[*room].contains("cli"), "src/{room}/ imports cli");
    }
    // every arrow there is: the known ones, and nothing new
    let known: BTreeSet<(&str, &str)> = [
        // config builds the physics from its types, and checks limits against its constants
        ("config", "control"),
        ("config", "model"),
        ("config", "sim"),
        ("sim", "control"),
        ("sim", "model"),
        ("objective", "config"),
        ("objective", "control"),
        ("objective", "ga"),
        ("objective", "sim"),
        ("fit", "config"),
        ("fit", "ga"),
        ("fit", "model"),
    ]
    .into_iter()
    .collect();
    for (room, edges) in &g {
        if room == "cli" {
            continue; // the top: it may use every room of the library
        }
        for e in edges {
            assert!(
                known.contains(&(room.as_str(), e.as_str())),
                "a new arrow src/{room}/ → crate::{e}: add it to ARCHITECTURE.md's layers and here, or remove it"
            );
        }
    }
}

/// The `super::<file>` names of one file of `src/ga/`, outside comments.
fn ga_imports(file: &str) -> (BTreeSet<String>, bool) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("src/ga")
        .join(format!("{file}.rs"));
    let text = std::fs::read_to_string(&path).unwrap();
    let code: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n");
    let mut names = BTreeSet::new();
    for part in code.split("super::").skip(1) {
        let name: String = part
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if !name.is_empty() {
            names.insert(name);
        }
    }
    let names_engine = code.contains("Engine");
    (names, names_engine)
}

/// Inside `ga/`, one-way layers: the core (`core`, `genes`, `operators`, `bound_penalty`)
/// imports only itself; each algorithm imports only the core and never names the executor's
/// `Engine`; only the executor (`engine`, `breed`, `local`, `restarts`, `islands`,
/// `checkpoint`) knows the algorithms.
#[test]
fn inside_ga_the_algorithms_see_only_the_core() {
    let core: BTreeSet<&str> = ["core", "genes", "operators", "bound_penalty"].into();
    let algorithms = ["cmaes", "shade", "nsga2", "genetic"];
    let rooms = core
        .iter()
        .map(|f| (*f, "core"))
        .chain(algorithms.map(|f| (f, "an algorithm")));
    for (f, layer) in rooms {
        let (names, engine) = ga_imports(f);
        let outside: Vec<_> = names
            .iter()
            .filter(|n| !core.contains(n.as_str()))
            .collect();
        assert!(
            outside.is_empty(),
            "src/ga/{f}.rs ({layer}) imports {outside:?}: it may see only the core"
        );
        assert!(
            !engine,
            "src/ga/{f}.rs ({layer}) names the executor's Engine"
        );
    }
}

/// Files a reader can hold: no source file over 800 lines but the two step loops.
#[test]
fn no_source_file_outgrows_a_reader() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut stack = vec![src.clone()];
    let mut big = Vec::new();
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()) {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let n = std::fs::read_to_string(&p).unwrap().lines().count();
                let rel = p.strip_prefix(&src).unwrap().to_string_lossy().into_owned();
                // the scalar and the batched step loops, each one kernel with its helpers
                if n > 800 && rel != "sim/mod.rs" && rel != "sim/batch.rs" {
                    big.push(format!("src/{rel}: {n} lines"));
                }
            }
        }
    }
    assert!(big.is_empty(), "split these along their seams: {big:?}");
}

/// A README a newcomer reads in five minutes (issue 28): at most 300 lines, the rest in
/// docs/.
#[test]
fn the_readme_stays_short() {
    let readme = Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md");
    let n = std::fs::read_to_string(&readme).unwrap().lines().count();
    assert!(n <= 300, "README.md has {n} lines; move detail into docs/");
}
