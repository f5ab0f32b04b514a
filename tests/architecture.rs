//! The house rules on who may import whom, read from the sources (no build, no GPU).
//!
//! Every `src/**/*.rs` file is read as text. Its code (comments and string literals blanked,
//! see [`code_lines`]; a `#[cfg(test)]` module and what follows it are left out, tests may reach
//! anything) gives the file's references: `use` trees (braces expanded) and inline paths that
//! start with `crate::`, `super::`, `self::` or a child module's name. A reference
//! lands in the deepest file its path names (`crate::volume::formats::LoadOptions` lands in
//! `src/volume/formats/mod.rs`). References into a crate root (`lib.rs`, `main.rs`) are not
//! counted: the root only declares modules and re-exports them. `main.rs` and `src/cli/` are the
//! binary crate, resolved against `main.rs`; the rest is the library.
//!
//! The rules:
//! - `scene` and `volume` never import each other (`scene` describes a volume, `volume` loads
//!   one; `open` bridges them from above, `voxel` holds their shared words from below);
//! - no file outside `src/vk/` names `ash::`, even in a comment (the issue's
//!   `grep -rn "ash::" src | grep -v "^src/vk/"`), but for the files in [`ASH_PENDING`];
//! - no two files import each other, unless one is the other's parent module (a child file is
//!   a part of its parent: `super::` is how Rust spells that) or the pair is in
//!   [`FILE_PAIRS`];
//! - no two top-level modules import each other, unless the pair is in [`MODULE_PAIRS`];
//! - the CPU reference imports nothing from `render/` (the GPU renderer it checks), and
//!   `policy/` (the pure rules both follow) imports neither.
//!
//! `VKVOL_ARCH_ROOT` points the test at another checkout (to see it fail on an older tree).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Files outside `src/vk/` that still name `ash::`, each with the reason. The test fails for a
/// file that names `ash::` and is not listed, and for a listed file that no longer does (then
/// delete its line), so the list can only shrink.
const ASH_PENDING: &[(&str, &str)] = &[];

/// Sibling files allowed to import each other, each with the reason they are one unit.
const FILE_PAIRS: &[(&str, &str, &str)] = &[
    (
        "viewer/app.rs",
        "viewer/input.rs",
        "one type: input.rs is `impl App`'s event handling, split off for length",
    ),
    (
        "viewer/app.rs",
        "viewer/stream.rs",
        "one type: stream.rs is `impl App`'s paged volumes (open, streamed frames, wakes), \
         split off for length and to keep app.rs's edits small",
    ),
    (
        "vk/device.rs",
        "vk/physical.rs",
        "one step, device creation: physical.rs chooses the GPU and fills device.rs's DeviceInfo",
    ),
];

/// Top-level modules allowed to import each other, each with the reason.
const MODULE_PAIRS: &[(&str, &str, &str)] = &[(
    "policy",
    "scene",
    "the rules read scenes (skipping's masks, strides), and a scene names its level rule \
     (`Scene::lod_policy`, SPEC 8): both are the scene's meaning, neither renders",
)];

/// The checkout under test.
fn root() -> PathBuf {
    std::env::var_os("VKVOL_ARCH_ROOT")
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from)
}

/// One source file: its path under `src/`, which crate it is in, its module path, its text.
struct File {
    rel: String,
    bin: bool,
    module: Vec<String>,
    text: String,
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("directory entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

fn read_files() -> Vec<File> {
    let src = root().join("src");
    let mut paths = Vec::new();
    rust_files(&src, &mut paths);
    paths
        .into_iter()
        .map(|p| {
            let rel = p
                .strip_prefix(&src)
                .expect("under src")
                .to_string_lossy()
                .replace('\\', "/");
            let bin = rel == "main.rs" || rel.starts_with("cli/");
            let mut module: Vec<String> = rel
                .trim_end_matches(".rs")
                .split('/')
                .map(str::to_string)
                .collect();
            if matches!(
                module.last().map(String::as_str),
                Some("mod" | "lib" | "main")
            ) {
                module.pop();
            }
            let text = std::fs::read_to_string(&p).expect("source file");
            File {
                rel,
                bin,
                module,
                text,
            }
        })
        .collect()
}

/// The file's code lines: comments dropped (whole-line `//` and the tail after ` //`), string
/// literals blanked (a message that says "use uint8" is no import), and nothing from the first
/// `#[cfg(test)]` on.
fn code_lines(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_string = false;
    for line in text.lines() {
        if line.trim_start().starts_with("#[cfg(test)]") {
            break;
        }
        let mut code = String::new();
        let mut chars = line.chars().peekable();
        while let Some(c) = chars.next() {
            if in_string {
                match c {
                    '\\' => {
                        chars.next();
                    }
                    '"' => {
                        in_string = false;
                        code.push('"');
                    }
                    _ => {}
                }
                continue;
            }
            match c {
                '"' => {
                    in_string = true;
                    code.push('"');
                }
                '/' if chars.peek() == Some(&'/') => break,
                // A char literal such as '"' or '{' is no string and no brace.
                '\'' => {
                    let rest: String = chars.clone().take(3).collect();
                    if rest.starts_with("\\") {
                        chars.next();
                        chars.next();
                    } else if rest.chars().nth(1) == Some('\'') {
                        chars.next();
                    }
                    code.push(' ');
                }
                _ => code.push(c),
            }
        }
        out.push(code);
    }
    out
}

/// Expands one `use` tree (`a::{b, c::{d, e}}`) into its paths.
fn expand(tree: &str) -> Vec<Vec<String>> {
    let tree = tree.trim();
    let Some(open) = tree.find('{') else {
        let name = tree.split(" as ").next().unwrap_or(tree);
        return vec![
            name.split("::")
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty())
                .collect(),
        ];
    };
    let Some(close) = tree.rfind('}') else {
        return Vec::new();
    };
    let prefix: Vec<String> = tree[..open]
        .split("::")
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect();
    let mut parts = Vec::new();
    let (mut depth, mut current) = (0, String::new());
    for c in tree[open + 1..close].chars() {
        match c {
            '{' => depth += 1,
            '}' => depth -= 1,
            _ => {}
        }
        if c == ',' && depth == 0 {
            parts.push(std::mem::take(&mut current));
        } else {
            current.push(c);
        }
    }
    parts.push(current);
    parts
        .iter()
        .filter(|p| !p.trim().is_empty())
        .flat_map(|p| expand(p))
        .map(|tail| prefix.iter().cloned().chain(tail).collect())
        .collect()
}

/// Every path the code names: `use` trees and inline `a::b` paths.
fn paths(code: &[String]) -> Vec<Vec<String>> {
    let joined = code.join("\n");
    let mut out = Vec::new();
    // `use` statements, which may span lines.
    let mut rest = joined.as_str();
    while let Some(i) = find_use(rest) {
        let after = &rest[i..];
        let end = after.find(';').unwrap_or(after.len());
        out.extend(expand(&after[4..end]));
        rest = &after[end.min(after.len())..];
    }
    // Inline paths.
    let bytes = joined.as_bytes();
    let ident = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
    let mut i = 0;
    while i < bytes.len() {
        if ident(bytes[i]) && (i == 0 || !(ident(bytes[i - 1]) || bytes[i - 1] == b':')) {
            let mut segs = Vec::new();
            let mut j = i;
            loop {
                let start = j;
                while j < bytes.len() && ident(bytes[j]) {
                    j += 1;
                }
                segs.push(joined[start..j].to_string());
                if bytes[j..].starts_with(b"::") && j + 2 < bytes.len() && ident(bytes[j + 2]) {
                    j += 2;
                } else {
                    break;
                }
            }
            if segs.len() > 1 {
                out.push(segs);
            }
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

/// The byte offset of the next `use ` that starts a statement (at a line start, after
/// `pub`/`pub(...)`), pointing at `use`.
fn find_use(text: &str) -> Option<usize> {
    let mut offset = 0;
    for line in text.split_inclusive('\n') {
        let trimmed = line.trim_start();
        let lead = line.len() - trimmed.len();
        let after_pub = if let Some(r) = trimmed.strip_prefix("pub(") {
            r.find(')').map(|k| &r[k + 1..])
        } else {
            trimmed.strip_prefix("pub ").or(Some(trimmed))
        };
        if let Some(a) = after_pub {
            let a2 = a.trim_start();
            if a2.starts_with("use ") {
                return Some(offset + lead + (trimmed.len() - a2.len()));
            }
        }
        offset += line.len();
    }
    None
}

/// Who imports whom: file (path under src/) to the files its code names.
fn file_graph(files: &[File]) -> BTreeMap<String, BTreeSet<String>> {
    let by_module: BTreeMap<(bool, Vec<String>), &str> = files
        .iter()
        .map(|f| ((f.bin, f.module.clone()), f.rel.as_str()))
        .collect();
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in files {
        let lines = code_lines(&f.text);
        for segs in paths(&lines) {
            let mut absolute: Vec<String> = match segs[0].as_str() {
                "crate" => segs[1..].to_vec(),
                "super" | "self" => {
                    let mut m = f.module.clone();
                    let mut s = segs.as_slice();
                    while let Some(first) = s.first() {
                        match first.as_str() {
                            "super" => {
                                m.pop();
                            }
                            "self" => {}
                            _ => break,
                        }
                        s = &s[1..];
                    }
                    m.extend(s.iter().cloned());
                    m
                }
                first => {
                    let mut child = f.module.clone();
                    child.push(first.to_string());
                    if !by_module.contains_key(&(f.bin, child)) {
                        continue;
                    }
                    f.module.iter().chain(&segs).cloned().collect()
                }
            };
            // The deepest file the path names; the crate root does not count.
            let mut target = None;
            while !absolute.is_empty() {
                if let Some(t) = by_module.get(&(f.bin, absolute.clone())) {
                    target = Some(*t);
                    break;
                }
                absolute.pop();
            }
            if let Some(t) = target.filter(|t| *t != f.rel) {
                graph
                    .entry(f.rel.clone())
                    .or_default()
                    .insert(t.to_string());
            }
        }
    }
    graph
}

/// The top-level module a file belongs to (`volume/formats/raw.rs` is `volume`).
fn top(rel: &str) -> &str {
    let first = rel.split('/').next().unwrap_or(rel);
    first.strip_suffix(".rs").unwrap_or(first)
}

fn imports(graph: &BTreeMap<String, BTreeSet<String>>, a: &str, b: &str) -> bool {
    graph.get(a).is_some_and(|t| t.contains(b))
}

/// True when `parent` is the module file directly above `child`.
fn is_parent(parent: &str, child: &str) -> bool {
    let dir = |p: &str| {
        p.rsplit_once('/')
            .map_or(String::new(), |(d, _)| d.to_string())
    };
    let module_of = |p: &str| {
        let p = p.trim_end_matches(".rs");
        p.strip_suffix("/mod").unwrap_or(p).to_string()
    };
    // The child's folder is the parent's module path.
    if child.ends_with("mod.rs") {
        !dir(child).is_empty() && dir(&dir(child)) == module_of(parent)
    } else {
        dir(child) == module_of(parent)
    }
}

#[test]
fn scene_and_volume_do_not_import_each_other() {
    let files = read_files();
    let graph = file_graph(&files);
    let mut found = Vec::new();
    for (from, to) in [("scene", "volume"), ("volume", "scene")] {
        for (a, targets) in &graph {
            for b in targets {
                if top(a) == from && top(b) == to {
                    found.push(format!("{a} imports {b}"));
                }
            }
        }
    }
    assert!(
        found.is_empty(),
        "scene describes, volume loads (src/open.rs bridges them): {found:#?}"
    );
}

#[test]
fn the_reference_imports_nothing_from_the_renderer_and_policies_neither() {
    let files = read_files();
    let graph = file_graph(&files);
    let mut found = Vec::new();
    for (from, to) in [
        ("reference", "render"),
        ("policy", "render"),
        ("policy", "reference"),
    ] {
        for (a, targets) in &graph {
            for b in targets {
                if !a.starts_with("cli/") && top(a) == from && top(b) == to {
                    found.push(format!("{a} imports {b}"));
                }
            }
        }
    }
    assert!(
        found.is_empty(),
        "the reference checks the renderer; the rules both follow live below both in \
         policy/: {found:#?}"
    );
}

#[test]
fn only_vk_names_ash() {
    let mut named = BTreeSet::new();
    for f in read_files() {
        if f.rel.starts_with("vk/") {
            continue;
        }
        let bytes = f.text.as_bytes();
        let hit = f.text.match_indices("ash::").any(|(i, _)| {
            i == 0 || !(bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'_')
        });
        if hit {
            named.insert(f.rel);
        }
    }
    let pending: BTreeSet<String> = ASH_PENDING.iter().map(|(f, _)| f.to_string()).collect();
    let new: Vec<&String> = named.difference(&pending).collect();
    let stale: Vec<&String> = pending.difference(&named).collect();
    assert!(
        new.is_empty(),
        "only src/vk/ calls ash; these files name `ash::`: {new:?}"
    );
    assert!(
        stale.is_empty(),
        "these files no longer name `ash::`: delete them from ASH_PENDING: {stale:?}"
    );
}

#[test]
fn no_two_files_import_each_other() {
    let files = read_files();
    let graph = file_graph(&files);
    let allowed = |a: &str, b: &str| {
        FILE_PAIRS
            .iter()
            .any(|(x, y, _)| (*x == a && *y == b) || (*x == b && *y == a))
    };
    let mut found = Vec::new();
    for (a, targets) in &graph {
        for b in targets {
            if a < b
                && imports(&graph, b, a)
                && !is_parent(a, b)
                && !is_parent(b, a)
                && !allowed(a, b)
            {
                found.push(format!("{a} <-> {b}"));
            }
        }
    }
    assert!(
        found.is_empty(),
        "files that import each other (split out what both need, or list the pair in \
         FILE_PAIRS with the reason they are one unit): {found:#?}"
    );
    // Every listed pair still is one; a pair that no longer imports both ways goes.
    for (a, b, _) in FILE_PAIRS {
        assert!(
            imports(&graph, a, b) && imports(&graph, b, a),
            "{a} and {b} no longer import each other: delete the pair from FILE_PAIRS"
        );
    }
}

#[test]
fn no_two_top_level_modules_import_each_other() {
    let files = read_files();
    let graph = file_graph(&files);
    let mut edges: BTreeMap<(String, String), String> = BTreeMap::new();
    for (a, targets) in &graph {
        for b in targets {
            if top(a) != top(b) {
                edges
                    .entry((top(a).to_string(), top(b).to_string()))
                    .or_insert_with(|| format!("{a} -> {b}"));
            }
        }
    }
    let allowed = |a: &str, b: &str| {
        MODULE_PAIRS
            .iter()
            .any(|(x, y, _)| (*x == a && *y == b) || (*x == b && *y == a))
    };
    let mut found = Vec::new();
    for ((a, b), example) in &edges {
        if a < b
            && !allowed(a, b)
            && let Some(back) = edges.get(&(b.clone(), a.clone()))
        {
            found.push(format!("{a} <-> {b} ({example}; {back})"));
        }
    }
    assert!(
        found.is_empty(),
        "top-level modules that import each other: {found:#?}"
    );
}

#[test]
fn the_reader_sees_the_imports_it_judges() {
    // The parser itself: a use tree with braces and renames, an inline path, strings and
    // comments ignored, test modules left out.
    let text = "use crate::{scene::Scene, volume::{self, cache::Cache as C}};\n\
                let s = \"use crate::study;\"; // crate::viewer::x\n\
                let v = crate::transfer::Lut::new();\n\
                #[cfg(test)]\n\
                mod tests { use crate::render::Pass; }\n";
    let mut got: Vec<String> = paths(&code_lines(text))
        .into_iter()
        .filter(|p| p[0] == "crate")
        .map(|p| p.join("::"))
        .collect();
    got.sort();
    got.dedup();
    assert_eq!(
        got,
        [
            "crate::scene::Scene",
            "crate::transfer::Lut::new",
            "crate::volume::cache::Cache",
            "crate::volume::self",
        ]
    );
    assert!(is_parent("scene/mod.rs", "scene/validate.rs"));
    assert!(is_parent(
        "volume/formats/dicom.rs",
        "volume/formats/dicom/file.rs"
    ));
    assert!(is_parent("volume/mod.rs", "volume/formats/mod.rs"));
    assert!(!is_parent("viewer/app.rs", "viewer/input.rs"));
    // The graph is not empty: the reader found the real imports.
    let graph = file_graph(&read_files());
    assert!(imports(&graph, "open.rs", "volume/cache.rs"), "{graph:#?}");
    assert!(imports(&graph, "scene/validate.rs", "scene/mod.rs"));
}
