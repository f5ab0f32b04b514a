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

/// The instructions of a module: (opcode, operands).
fn instructions(words: &[u32]) -> Vec<(u32, &[u32])> {
    let mut out = Vec::new();
    let mut at = 5;
    while at < words.len() {
        let count = (words[at] >> 16).max(1) as usize;
        out.push((
            words[at] & 0xffff,
            &words[at + 1..(at + count).min(words.len())],
        ));
        at += count;
    }
    out
}

/// Every pass reads its flags as the specialization constant the renderer sets
/// (`vk::SPEC_FLAGS`; `build.rs` makes it from the reads of `scene_flags`): one `OpSpecConstant`
/// with that `SpecId`, and no load of the variable left. Without it a pipeline would run with
/// every flag off.
#[test]
fn every_pass_reads_its_flags_as_a_specialization_constant() {
    const OP_NAME: u32 = 5;
    const OP_SPEC_CONSTANT: u32 = 50;
    const OP_LOAD: u32 = 61;
    const OP_DECORATE: u32 = 71;
    const SPEC_ID: u32 = 1;
    let passes = vkvol::render::shaders::ALL.iter().filter(|(name, _)| {
        // The utilities and the viewer's accumulation pass read no scene flags.
        !["minmax", "gradients", "accumulate"]
            .iter()
            .any(|u| name.starts_with(u))
    });
    let mut checked = 0;
    for (name, bytes) in passes {
        let words = ash::util::read_spv(&mut std::io::Cursor::new(bytes)).expect(name);
        let ins = instructions(&words);
        let spec_ids: Vec<u32> = ins
            .iter()
            .filter(|(op, o)| {
                *op == OP_DECORATE && o.get(1..3) == Some(&[SPEC_ID, vkvol::vk::SPEC_FLAGS])
            })
            .map(|(_, o)| o[0])
            .collect();
        assert_eq!(
            spec_ids.len(),
            1,
            "{name}: one SpecId decoration for the flags"
        );
        assert!(
            ins.iter()
                .any(|(op, o)| *op == OP_SPEC_CONSTANT && o.get(1) == Some(&spec_ids[0])),
            "{name}: the flags SpecId decorates an OpSpecConstant"
        );
        let name_bytes = b"scene_flags\0";
        let var = ins.iter().find_map(|(op, o)| {
            let text: Vec<u8> = o.iter().skip(1).flat_map(|w| w.to_le_bytes()).collect();
            (*op == OP_NAME && text.starts_with(name_bytes)).then(|| o[0])
        });
        if let Some(var) = var {
            assert!(
                !ins.iter()
                    .any(|(op, o)| *op == OP_LOAD && o.get(2) == Some(&var)),
                "{name}: scene_flags is still loaded at run time"
            );
        }
        checked += 1;
    }
    assert!(checked >= 8, "only {checked} pass modules found");
}

/// The DVR passes (on the lattice and adaptive) vote across the subgroup (`build.rs` makes the vote from the
/// calls of `subgroup_all`), declaring the capabilities it needs; the other passes do not vote.
/// `without_votes`, the module for a device without votes, has neither vote nor capability, and
/// spirv-val accepts it (where spirv-tools is installed, as CI installs it).
#[test]
fn the_lattice_dvr_passes_vote_and_the_module_without_votes_is_valid() {
    const OP_CAPABILITY: u32 = 17;
    const OP_GROUP_NON_UNIFORM_ALL: u32 = 334;
    const GROUP_NON_UNIFORM_VOTE: u32 = 62;
    let votes = |words: &[u32]| {
        let ins = instructions(words);
        (
            ins.iter()
                .filter(|(op, _)| *op == OP_GROUP_NON_UNIFORM_ALL)
                .count(),
            ins.iter()
                .any(|(op, o)| *op == OP_CAPABILITY && o == &[GROUP_NON_UNIFORM_VOTE]),
        )
    };
    let spirv_val = std::process::Command::new("spirv-val")
        .arg("--version")
        .output()
        .is_ok();
    if !spirv_val {
        eprintln!("spirv-val not found (spirv-tools): the stripped modules are not validated here");
    }
    let mut voting = 0;
    for (name, bytes) in vkvol::render::shaders::ALL {
        let words = ash::util::read_spv(&mut std::io::Cursor::new(bytes)).expect(name);
        let (calls, capable) = votes(&words);
        let dvr = name.starts_with("dvr-") || name.starts_with("dvr.");
        // Adaptive DVR votes too: its runs read on through clear samples as the lattice's.
        let expected = dvr;
        assert_eq!(calls > 0, expected, "{name}: {calls} votes");
        assert_eq!(capable, expected, "{name}: the vote capability");
        if !expected {
            continue;
        }
        voting += 1;
        let stripped = vkvol::render::shaders::without_votes(bytes);
        let stripped_words = ash::util::read_spv(&mut std::io::Cursor::new(&stripped)).expect(name);
        assert_eq!(votes(&stripped_words), (0, false), "{name} without votes");
        assert_eq!(
            stripped_words.len(),
            words.len() - 4,
            "{name}: two capabilities fewer"
        );
        if spirv_val {
            let path = std::env::temp_dir().join(format!("vkvol-novote-{name}.spv"));
            std::fs::write(&path, &stripped).expect("write");
            let out = std::process::Command::new("spirv-val")
                .args(["--target-env", "vulkan1.2"])
                .arg(&path)
                .output()
                .expect("spirv-val runs");
            assert!(
                out.status.success(),
                "{name} without votes: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
    assert!(voting >= 4, "only {voting} voting DVR modules");
}
