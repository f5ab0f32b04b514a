//! The committed `spirv/` folder matches what `build.rs` compiles from `glsl/` today.

use std::path::Path;

#[test]
fn committed_spirv_is_fresh() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("spirv");
    let mut stale = Vec::new();
    for (name, built) in vkvol::render::shaders::ALL {
        match std::fs::read(dir.join(name)) {
            Ok(committed) if committed == *built => {}
            Ok(_) => stale.push(format!("{name} (differs)")),
            Err(e) => stale.push(format!("{name} ({e})")),
        }
    }
    assert!(
        stale.is_empty(),
        "spirv/ is stale against glsl/: {}; run `VKVOL_WRITE_SPIRV=1 cargo build` and commit spirv/",
        stale.join(", ")
    );
    for entry in std::fs::read_dir(&dir).expect("spirv/ exists") {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        assert!(
            vkvol::render::shaders::ALL.iter().any(|(n, _)| *n == name),
            "spirv/{name} is not built from glsl/ any more: delete it"
        );
    }
}

#[test]
fn embedded_modules_are_spirv() {
    for (name, bytes) in vkvol::render::shaders::ALL {
        let words = ash::util::read_spv(&mut std::io::Cursor::new(bytes)).expect(name);
        assert_eq!(words[0], 0x0723_0203, "{name}: SPIR-V magic");
    }
}
