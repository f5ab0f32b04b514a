//! The binding table held to the shaders: `build.rs` reads every compiled module's resource
//! bindings out of naga (`bindings.rs` in `OUT_DIR`), and these tests fail when the descriptor
//! set layout the renderer builds ([`super::BINDINGS`]), or the table in this module's parent
//! doc, disagrees with what any shader declares.

include!(concat!(env!("OUT_DIR"), "/bindings.rs"));

/// The layout's descriptor type as `bindings.rs` names kinds (`SAMPLED_IMAGE` is
/// `sampled_image`).
fn kind(ty: impl std::fmt::Debug) -> String {
    format!("{ty:?}").to_lowercase()
}

#[test]
fn every_shader_binding_is_in_the_layout_with_its_type() {
    assert!(SHADER_BINDINGS.len() > 10, "build.rs found the bindings");
    for &(module, set, binding, shader_kind, name) in SHADER_BINDINGS {
        assert_eq!(
            set, 0,
            "{module}: `{name}` is in set {set}; the renderer has one set"
        );
        let layout = super::BINDINGS.iter().find(|(b, _)| *b == binding);
        let Some((_, ty)) = layout else {
            panic!("{module}: `{name}` at binding {binding} is not in the descriptor layout");
        };
        assert_eq!(
            kind(ty),
            shader_kind,
            "{module}: `{name}` at binding {binding} is a {shader_kind} in the shader"
        );
    }
}

#[test]
fn every_layout_binding_is_declared_by_some_shader() {
    for (binding, ty) in super::BINDINGS {
        assert!(
            SHADER_BINDINGS
                .iter()
                .any(|&(_, _, b, k, _)| b == binding && k == kind(ty)),
            "binding {binding} ({}) is in the layout but no shader declares it",
            kind(ty)
        );
    }
}

#[test]
fn the_doc_table_lists_every_binding() {
    // The rows `//! | N | ... |` of render/mod.rs's doc.
    let documented: std::collections::BTreeSet<u32> = include_str!("mod.rs")
        .lines()
        .filter_map(|l| l.strip_prefix("//! | "))
        .filter_map(|l| l.split(' ').next()?.parse().ok())
        .collect();
    let declared: std::collections::BTreeSet<u32> =
        SHADER_BINDINGS.iter().map(|&(_, _, b, _, _)| b).collect();
    assert_eq!(
        documented, declared,
        "render/mod.rs's binding table against the shaders"
    );
}
