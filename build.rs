//! Compiles `glsl/*.comp` to SPIR-V with naga (glsl-in, validator, spv-out).
//!
//! [`PASSES`] is the one list of modules: each pass with the specializations it is built with
//! (a `#define` per feature, so a scene that does not use a feature does not pay for its code:
//! on a SIMD CPU driver such as lavapipe both sides of a branch run). `modules.rs` in `OUT_DIR`
//! embeds every module by name for the crate.
//!
//! naga has no `#include`, so `#include "file"` lines are expanded here and every line of the
//! expanded text remembers its file and line; naga's diagnostics are printed against the right
//! file. Each pass is built once per output format (`OUT_FORMAT` = `rgba8` or `rgba32f`: a storage
//! image's format qualifier must match its view). Modules go to `OUT_DIR` (what the crate embeds);
//! with `VKVOL_WRITE_SPIRV=1` they are also written to `spirv/`, the committed copy that a test
//! checks for staleness and CI runs `spirv-val` on.

use std::collections::HashSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The passes, one compute shader each, and their specializations: one module for every
/// combination of one choice per axis (`""` is the feature left out). A feature `f` defines `F`
/// in the shader and adds `-f` to the module's name (`dvr-oc-shade.rgba8.spv`). Every pass is
/// also built for each volume layout ([`LAYOUTS`]).
const PASSES: &[(&str, &[&[&str]])] = &[
    (
        "dvr",
        &[
            &["", "oc", "adaptive"],
            &["", "shade", "shade_volume"],
            MARCH_LAYOUTS,
        ],
    ),
    ("mip", &[MARCH_LAYOUTS]),
    ("iso", &[MARCH_LAYOUTS]),
    ("ceiling", &[LAYOUTS]),
    ("dvr_preint", &[LAYOUTS]),
];

/// The volume's layouts on the device (`VolumeLayout` in `src/render/mod.rs`): a 3D texture,
/// slice pairs in an RG 2D array (`PAIRS`), or corner texels (`CORNERS`).
const LAYOUTS: &[&str] = &["", "pairs", "corners"];

/// The layouts of the marching passes (DVR, MIP, iso): [`LAYOUTS`] and the paged volume
/// (`PAGED`: a brick pool in a plain 3D texture, `glsl/paging.glsl`; `paged_pairs`: the pool
/// in slice pairs, for CPU devices, which defines `PAGED` and `PAIRS`), one paged path beside
/// the unpaged ones: the two pools differ in their texel reads only.
const MARCH_LAYOUTS: &[&str] = &["", "pairs", "corners", "paged", "paged_pairs"];

/// Features the paged path is not built with: adaptive steps and the precomputed gradient
/// volume read level 0's whole-volume tables, which a paged volume does not have.
const NOT_PAGED: &[&str] = &["adaptive", "shade_volume"];

/// Whether a combination is built ([`NOT_PAGED`]).
fn built(features: &[&str]) -> bool {
    let paged = features.iter().any(|f| f.starts_with("paged"));
    !(paged && features.iter().any(|f| NOT_PAGED.contains(f)))
}

/// Every combination of one choice per axis of `axes`.
fn combinations(axes: &[&[&'static str]]) -> Vec<Vec<&'static str>> {
    let mut out = vec![Vec::new()];
    for axis in axes {
        out = out
            .iter()
            .flat_map(|prefix| {
                axis.iter().map(move |choice| {
                    let mut v = prefix.clone();
                    if !choice.is_empty() {
                        v.push(*choice);
                    }
                    v
                })
            })
            .collect();
    }
    out
}
/// Output storage-image formats each pass is built for.
const FORMATS: &[&str] = &["rgba8", "rgba32f"];
/// Compute shaders that write no image: built once per layout (the shared include still needs a
/// format).
const UTILITIES: &[&str] = &["minmax", "gradients"];
/// Compute shaders with their own descriptor set, outside the passes' binding table (so
/// `bindings.rs` leaves them out): built once, as `NAME.spv`.
const STANDALONE: &[&str] = &["accumulate"];

/// The expanded source and, for each of its lines, where it came from.
struct Expanded {
    text: String,
    origin: Vec<(PathBuf, usize)>,
}

fn expand(path: &Path, seen: &mut HashSet<PathBuf>, out: &mut Expanded) -> Result<(), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if !seen.insert(path.to_path_buf()) {
        return Err(format!(
            "{}: included twice (include cycle?)",
            path.display()
        ));
    }
    println!("cargo:rerun-if-changed={}", path.display());
    for (i, line) in text.lines().enumerate() {
        let trimmed = line.trim_start();
        if let Some(rest) = trimmed.strip_prefix("#include") {
            let name = rest.trim().trim_matches('"');
            let dir = path.parent().unwrap_or(Path::new("."));
            expand(&dir.join(name), seen, out)
                .map_err(|e| format!("{e}\n  included from {}:{}", path.display(), i + 1))?;
        } else {
            out.text.push_str(line);
            out.text.push('\n');
            out.origin.push((path.to_path_buf(), i + 1));
        }
    }
    Ok(())
}

/// Turns naga's "line N" of the expanded text into "file:line".
fn locate(exp: &Expanded, line: usize) -> String {
    match exp.origin.get(line.saturating_sub(1)) {
        Some((file, l)) => format!("{}:{l}", file.display()),
        None => format!("<expanded>:{line}"),
    }
}

/// Writes `params_layout.rs`: the member names and std140 offsets of the `Params` block as naga
/// laid it out, so a unit test can hold the Rust struct to the shader's layout.
fn write_params_layout(module: &naga::Module, out_dir: &Path) {
    let mut text =
        String::from("/// `(member, offset)` of the shader's `Params` block, from naga.\n");
    text.push_str("pub const PARAMS_LAYOUT: &[(&str, u32)] = &[\n");
    let mut span = 0;
    for (_, ty) in module.types.iter() {
        if ty.name.as_deref() != Some("Params") {
            continue;
        }
        if let naga::TypeInner::Struct { members, span: s } = &ty.inner {
            span = *s;
            for m in members {
                let _ = writeln!(
                    text,
                    "    ({:?}, {}),",
                    m.name.as_deref().unwrap_or(""),
                    m.offset
                );
            }
        }
    }
    text.push_str("];\n/// Size of the shader's `Params` block in bytes.\n");
    let _ = writeln!(text, "pub const PARAMS_SIZE: u32 = {span};");
    // The workgroup size `common.glsl` declares for every pass: dispatches divide by it.
    let size = module
        .entry_points
        .first()
        .map_or([1; 3], |e| e.workgroup_size);
    text.push_str(
        "/// `local_size` of the passes (from `common.glsl`), for dispatch group counts.\n",
    );
    let _ = writeln!(text, "pub const WORKGROUP_SIZE: [u32; 3] = {size:?};");
    // The `FLAG_*` constants, in declaration order, with the values the module holds.
    text.push_str("/// `(name, value)` of every `FLAG_*` constant in `common.glsl`, from naga.\n");
    text.push_str("pub const FLAGS: &[(&str, u32)] = &[\n");
    for (_, c) in module.constants.iter() {
        let Some(name) = c.name.as_deref().filter(|n| n.starts_with("FLAG_")) else {
            continue;
        };
        if let naga::Expression::Literal(naga::Literal::U32(v)) = module.global_expressions[c.init]
        {
            let _ = writeln!(text, "    ({name:?}, {v}),");
        }
    }
    text.push_str("];\n");
    std::fs::write(out_dir.join("params_layout.rs"), text).expect("OUT_DIR is writable");
}

/// One line per resource binding `module` declares, `(module, set, binding, kind, name)`, for
/// `bindings.rs`: the kind is the descriptor type the resource needs (`sampled_image`,
/// `storage_image`, `sampler`, `uniform_buffer`, `storage_buffer`), read from naga's global
/// variables, so a test can hold the Rust descriptor set layout to what the shaders declare.
/// Self-contained: `main` calls it once per compiled module and [`write_bindings`] once.
fn binding_rows(module_name: &str, module: &naga::Module) -> String {
    let mut rows = String::new();
    for (_, var) in module.global_variables.iter() {
        let Some(binding) = &var.binding else {
            continue;
        };
        let kind = match (&var.space, &module.types[var.ty].inner) {
            (naga::AddressSpace::Uniform, _) => "uniform_buffer",
            (naga::AddressSpace::Storage { .. }, _) => "storage_buffer",
            (_, naga::TypeInner::Sampler { .. }) => "sampler",
            (
                _,
                naga::TypeInner::Image {
                    class: naga::ImageClass::Storage { .. },
                    ..
                },
            ) => "storage_image",
            (_, naga::TypeInner::Image { .. }) => "sampled_image",
            _ => "other",
        };
        let _ = writeln!(
            rows,
            "    ({module_name:?}, {}, {}, {kind:?}, {:?}),",
            binding.group,
            binding.binding,
            // A buffer block's instance may be anonymous: then the block's name.
            var.name
                .as_deref()
                .or(module.types[var.ty].name.as_deref())
                .unwrap_or("")
        );
    }
    rows
}

/// Writes `bindings.rs` from [`binding_rows`]' lines of every module.
fn write_bindings(rows: &str, out_dir: &Path) {
    let text = format!(
        "/// `(module, set, binding, kind, name)` of every resource each compiled module \
         declares, from naga.\npub const SHADER_BINDINGS: &[(&str, u32, u32, &str, &str)] = \
         &[\n{rows}];\n"
    );
    std::fs::write(out_dir.join("bindings.rs"), text).expect("OUT_DIR is writable");
}

fn compile(pass: &str, format: &str, features: &[&str]) -> Result<(Vec<u8>, naga::Module), String> {
    let path = PathBuf::from("glsl").join(format!("{pass}.comp"));
    let mut exp = Expanded {
        text: String::new(),
        origin: Vec::new(),
    };
    expand(&path, &mut HashSet::new(), &mut exp)?;

    let mut options = naga::front::glsl::Options::from(naga::ShaderStage::Compute);
    options
        .defines
        .insert("OUT_FORMAT".to_string(), format.to_string());
    for feature in features {
        // The pool in slice pairs is the paged path with the PAIRS binding and reads.
        let defines: &[&str] = if *feature == "paged_pairs" {
            &["paged", "pairs"]
        } else {
            std::slice::from_ref(feature)
        };
        for define in defines {
            options
                .defines
                .insert(define.to_uppercase(), "1".to_string());
        }
    }
    let module = naga::front::glsl::Frontend::default()
        .parse(&options, &exp.text)
        .map_err(|errors| {
            let mut msg = String::new();
            for e in &errors.errors {
                let loc = e
                    .location(&exp.text)
                    .map(|l| l.line_number as usize)
                    .unwrap_or(0);
                let _ = writeln!(msg, "{}: error: {}", locate(&exp, loc), e.kind);
            }
            msg
        })?;

    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        // Immediates: the push constant that indexes the parameter block (glsl/common.glsl).
        naga::valid::Capabilities::default() | naga::valid::Capabilities::IMMEDIATES,
    )
    .validate(&module)
    .map_err(|e| {
        let mut msg = String::new();
        for (span, label) in e.spans() {
            let loc = span.location(&exp.text).line_number as usize;
            let _ = writeln!(msg, "{}: {label}", locate(&exp, loc));
        }
        let _ = write!(
            msg,
            "validation error in {pass}.comp ({format}): {}",
            e.as_inner()
        );
        let mut source = std::error::Error::source(e.as_inner());
        while let Some(s) = source {
            let _ = write!(msg, ": {s}");
            source = s.source();
        }
        msg.push('\n');
        msg
    })?;

    let spv_options = naga::back::spv::Options {
        lang_version: (1, 3),
        // Explicit flags: naga's default depends on the build profile, and the output must not.
        // DEBUG keeps names in the module, so spirv-dis and validation messages read well.
        flags: naga::back::spv::WriterFlags::DEBUG,
        // No binding map: every resource keeps the set and binding its GLSL declares.
        fake_missing_bindings: true,
        // Our loops are bounded by max_steps already; the injected counters would only cost time.
        force_loop_bounding: false,
        ..Default::default()
    };
    let pipeline = naga::back::spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: "main".to_string(),
    };
    let words = naga::back::spv::write_vec(&module, &info, &spv_options, Some(&pipeline))
        .map_err(|e| format!("{pass}.comp ({format}): SPIR-V output failed: {e}"))?;
    let words = specialize_flags(&words).map_err(|e| format!("{pass}.comp ({format}): {e}"))?;
    let words = subgroup_votes(&words).map_err(|e| format!("{pass}.comp ({format}): {e}"))?;
    Ok((words.iter().flat_map(|w| w.to_le_bytes()).collect(), module))
}

/// The private variable whose reads become a specialization constant ([`specialize_flags`]).
const FLAGS_VARIABLE: &str = "scene_flags";
/// Its specialization constant ID (`SPEC_FLAGS` in `src/vk/pipeline.rs`, which builds the
/// pipelines with it).
const FLAGS_SPEC_ID: u32 = 0;

// The SPIR-V opcodes and decoration [`specialize_flags`] reads and writes.
const OP_NAME: u32 = 5;
const OP_TYPE_INT: u32 = 21;
const OP_SPEC_CONSTANT: u32 = 50;
const OP_FUNCTION_CALL: u32 = 57;
const OP_LOAD: u32 = 61;
const OP_STORE: u32 = 62;
const OP_COPY_MEMORY: u32 = 63;
const OP_ACCESS_CHAIN: u32 = 65;
const OP_DECORATE: u32 = 71;
const OP_MEMBER_DECORATE: u32 = 72;
const OP_COPY_OBJECT: u32 = 83;
const DECORATION_SPEC_ID: u32 = 1;

/// The words of a SPIR-V module's header, before its instructions.
const SPIRV_HEADER: usize = 5;

/// The instructions of a SPIR-V module, each with its opcode word.
fn spirv_instructions(words: &[u32]) -> impl Iterator<Item = &[u32]> {
    let mut at = SPIRV_HEADER;
    std::iter::from_fn(move || {
        let count = ((*words.get(at)? >> 16) as usize).max(1);
        let ins = words.get(at..at + count)?;
        at += count;
        Some(ins)
    })
}

fn opcode(ins: &[u32]) -> u32 {
    ins[0] & 0xffff
}

/// The id that an `OpName` names `name`, if any.
fn named_id(words: &[u32], name: &str) -> Option<u32> {
    spirv_instructions(words)
        .find(|i| {
            opcode(i) == OP_NAME && i.len() > 2 && {
                let bytes: Vec<u8> = i[2..].iter().flat_map(|w| w.to_le_bytes()).collect();
                let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
                bytes[..end] == *name.as_bytes()
            }
        })
        .map(|i| i[1])
}

/// The id of the module's 32-bit unsigned integer type.
fn uint_type(words: &[u32]) -> Option<u32> {
    spirv_instructions(words)
        .find(|i| opcode(i) == OP_TYPE_INT && i.get(2..4) == Some(&[32, 0]))
        .map(|i| i[1])
}

/// naga writes no specialization constants (its overrides must be resolved before SPIR-V), so
/// the one the passes need is made here: every `OpLoad` of the private `uint` named
/// [`FLAGS_VARIABLE`] becomes an `OpCopyObject` of a new `OpSpecConstant` (default 0, `SpecId`
/// [`FLAGS_SPEC_ID`]). The variable is never written, so this changes no value a shader can
/// see unless the pipeline specializes the constant. A module without the variable is returned
/// as it is; one that uses it other than by loads is an error.
fn specialize_flags(words: &[u32]) -> Result<Vec<u32>, String> {
    let Some(var) = named_id(words, FLAGS_VARIABLE) else {
        return Ok(words.to_vec());
    };
    let uint = uint_type(words).ok_or("no 32-bit uint type beside scene_flags")?;
    let spec = words[3];
    let mut out = words[..SPIRV_HEADER].to_vec();
    out[3] = spec + 1; // the id bound
    let mut decorated = false;
    for ins in spirv_instructions(words) {
        let op = opcode(ins);
        if !decorated && (op == OP_DECORATE || op == OP_MEMBER_DECORATE) {
            out.extend([
                4 << 16 | OP_DECORATE,
                spec,
                DECORATION_SPEC_ID,
                FLAGS_SPEC_ID,
            ]);
            decorated = true;
        }
        if op == OP_LOAD && ins.get(3) == Some(&var) {
            out.extend([4 << 16 | OP_COPY_OBJECT, ins[1], ins[2], spec]);
            continue;
        }
        // A store, an access chain or a call that takes the variable's address.
        let written = match op {
            OP_STORE | OP_COPY_MEMORY => ins.get(1) == Some(&var) || ins.get(2) == Some(&var),
            OP_ACCESS_CHAIN => ins.get(3) == Some(&var),
            OP_FUNCTION_CALL => ins.get(4..).is_some_and(|args| args.contains(&var)),
            _ => false,
        };
        if written {
            return Err(format!(
                "{FLAGS_VARIABLE} is used other than by loads (opcode {op}): it must only be read"
            ));
        }
        out.extend_from_slice(ins);
        if op == OP_TYPE_INT && ins[1] == uint {
            out.extend([4 << 16 | OP_SPEC_CONSTANT, uint, spec, 0]);
        }
    }
    if !decorated {
        return Err("no decorations to place the SpecId beside".into());
    }
    Ok(out)
}

/// The function whose calls become a subgroup vote ([`subgroup_votes`]).
const VOTE_FUNCTION: &str = "subgroup_all";
const OP_CAPABILITY: u32 = 17;
const OP_CONSTANT: u32 = 43;
const OP_GROUP_NON_UNIFORM_ALL: u32 = 334;
const CAPABILITY_GROUP_NON_UNIFORM: u32 = 61;
const CAPABILITY_GROUP_NON_UNIFORM_VOTE: u32 = 62;
const SCOPE_SUBGROUP: u32 = 3;

/// naga's GLSL front end has no subgroup votes, so a pass that needs `subgroupAll` calls a
/// function named [`VOTE_FUNCTION`] (`glsl/common.glsl`), and every call of it becomes an
/// `OpGroupNonUniformAll` over the subgroup, with the capabilities it needs. A module that
/// calls no such function is returned as it is.
fn subgroup_votes(words: &[u32]) -> Result<Vec<u32>, String> {
    let Some(function) = named_id(words, VOTE_FUNCTION) else {
        return Ok(words.to_vec());
    };
    let is_vote = |i: &[u32]| opcode(i) == OP_FUNCTION_CALL && i.get(3) == Some(&function);
    if !spirv_instructions(words).any(is_vote) {
        return Ok(words.to_vec());
    }
    let uint = uint_type(words).ok_or("no 32-bit uint type for the vote's scope")?;
    let scope = words[3];
    let mut out = words[..SPIRV_HEADER].to_vec();
    out[3] = scope + 1; // the id bound
    let mut capable = false;
    for ins in spirv_instructions(words) {
        let op = opcode(ins);
        if is_vote(ins) {
            let [_, ty, result, _, arg] = ins else {
                return Err(format!("{VOTE_FUNCTION} must take one argument"));
            };
            out.extend([
                5 << 16 | OP_GROUP_NON_UNIFORM_ALL,
                *ty,
                *result,
                scope,
                *arg,
            ]);
            continue;
        }
        out.extend_from_slice(ins);
        if op == OP_CAPABILITY && !capable {
            out.extend([2 << 16 | OP_CAPABILITY, CAPABILITY_GROUP_NON_UNIFORM]);
            out.extend([2 << 16 | OP_CAPABILITY, CAPABILITY_GROUP_NON_UNIFORM_VOTE]);
            capable = true;
        }
        if op == OP_TYPE_INT && ins[1] == uint {
            out.extend([4 << 16 | OP_CONSTANT, uint, scope, SCOPE_SUBGROUP]);
        }
    }
    Ok(out)
}

/// A module's name before its format: the pass and its features, joined by `-`.
fn stem(pass: &str, features: &[&str]) -> String {
    std::iter::once(pass)
        .chain(features.iter().copied())
        .collect::<Vec<_>>()
        .join("-")
}

fn main() {
    println!("cargo:rerun-if-changed=glsl");
    println!("cargo:rerun-if-env-changed=VKVOL_WRITE_SPIRV");
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    let write_committed = std::env::var("VKVOL_WRITE_SPIRV").is_ok_and(|v| v == "1");
    let mut failed = false;
    let mut bindings = String::new();
    let mut builds = Vec::new();
    for (pass, axes) in PASSES {
        for features in combinations(axes).into_iter().filter(|f| built(f)) {
            let stem = stem(pass, &features);
            for format in FORMATS {
                builds.push((
                    *pass,
                    *format,
                    features.clone(),
                    format!("{stem}.{format}.spv"),
                ));
            }
        }
    }
    for u in UTILITIES {
        for features in combinations(&[LAYOUTS]) {
            let name = format!("{}.spv", stem(u, &features));
            builds.push((*u, "rgba32f", features, name));
        }
    }
    for s in STANDALONE {
        builds.push((*s, "rgba32f", Vec::new(), format!("{s}.spv")));
    }
    let mut modules = String::from(
        "/// Every module `build.rs` produces, by file name (what `spirv/` must hold).\n\
         pub const ALL: &[(&str, &[u8])] = &[\n",
    );
    for (pass, format, features, name) in &builds {
        let _ = writeln!(
            modules,
            "    ({name:?}, include_bytes!(concat!(env!(\"OUT_DIR\"), \"/{name}\"))),"
        );
        match compile(pass, format, features) {
            Ok((bytes, module)) => {
                if *pass == "dvr" && features.is_empty() {
                    write_params_layout(&module, &out_dir);
                }
                if !STANDALONE.contains(pass) {
                    bindings.push_str(&binding_rows(name, &module));
                }
                std::fs::write(out_dir.join(name), &bytes).expect("OUT_DIR is writable");
                if write_committed {
                    std::fs::create_dir_all("spirv").expect("spirv/ can be created");
                    std::fs::write(Path::new("spirv").join(name), &bytes)
                        .expect("spirv/ is writable");
                }
            }
            Err(msg) => {
                for line in msg.lines() {
                    println!("cargo:warning={line}");
                }
                eprintln!("{msg}");
                failed = true;
            }
        }
    }
    modules.push_str("];\n");
    std::fs::write(out_dir.join("modules.rs"), modules).expect("OUT_DIR is writable");
    write_bindings(&bindings, &out_dir);
    if failed {
        panic!("shader compilation failed (see the messages above, with file and line)");
    }
}
