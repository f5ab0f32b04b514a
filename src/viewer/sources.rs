//! The volume selector's entries: scene presets, the volume files of a folder and the analytic
//! fields.

use std::path::{Path, PathBuf};

use crate::volume::synthetic::FieldKind;

/// Where a volume-selector entry comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum SourceKind {
    /// A scene preset: the whole scene is replaced.
    Scene(PathBuf),
    /// A volume file: the current settings stay, the volume changes.
    Volume(PathBuf),
    /// An analytic field.
    Synthetic(FieldKind),
}

/// One entry of the volume selector.
#[derive(Clone, Debug, PartialEq)]
pub struct Source {
    /// What the selector shows.
    pub label: String,
    /// What it loads.
    pub kind: SourceKind,
}

/// The selector's entries: `scenes/*.json` presets, the volume files in `volumes_dir` (notes,
/// scenes and the noise textures left out) and the analytic fields.
pub fn list_sources(volumes_dir: &Path, scenes_dir: &Path) -> Vec<Source> {
    let files = |dir: &Path| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
            .map(|it| it.filter_map(|e| e.ok().map(|e| e.path())).collect())
            .unwrap_or_default();
        v.retain(|p| p.is_file());
        v.sort();
        v
    };
    let name = |p: &Path| {
        p.file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
    };
    let mut out = Vec::new();
    for p in files(scenes_dir) {
        if p.extension().is_some_and(|e| e == "json") {
            out.push(Source {
                label: format!("scene: {}", name(&p)),
                kind: SourceKind::Scene(p),
            });
        }
    }
    for p in files(volumes_dir) {
        let lower = name(&p).to_lowercase();
        let skip = [".md", ".txt", ".json"].iter().any(|e| lower.ends_with(e))
            || (lower.ends_with(".png") && lower.contains("noise"));
        if !skip {
            out.push(Source {
                label: name(&p),
                kind: SourceKind::Volume(p),
            });
        }
    }
    for kind in [FieldKind::MarschnerLobb, FieldKind::Sphere] {
        out.push(Source {
            label: format!("synthetic: {}", kind.name()),
            kind: SourceKind::Synthetic(kind),
        });
    }
    out
}

/// The entry that shows `scene`'s volume, if any.
pub fn find(sources: &[Source], scene: &crate::scene::Scene) -> Option<usize> {
    let path = scene
        .volume_path()
        .and_then(|p| std::path::absolute(p).ok());
    let kind = scene.volume.synthetic.as_ref().map(|s| s.kind);
    sources.iter().position(|s| match &s.kind {
        SourceKind::Volume(p) => path.is_some() && std::path::absolute(p).ok() == path,
        SourceKind::Synthetic(k) => kind == Some(*k),
        SourceKind::Scene(_) => false,
    })
}
