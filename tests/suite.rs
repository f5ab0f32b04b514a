//! The README's two commands stay what `cargo suite` and `.ci/run` do (issue 29): the README
//! opens with exactly the two commands, its install line lists `.ci/packages` word for word,
//! the cargo alias runs `vkvol suite`, and `.ci/run` calls `cargo suite`. (That the suite
//! installs and runs on a bare machine was checked on a Debian chroot: docs/frontdoor/bare.md.)

use std::path::Path;

fn read(rel: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(rel))
        .unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn packages() -> Vec<String> {
    read(".ci/packages")
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(str::to_string)
        .collect()
}

#[test]
fn the_readme_opens_with_the_two_commands() {
    let readme = read("README.md");
    let block: Vec<&str> = readme
        .split("```sh\n")
        .nth(1)
        .and_then(|b| b.split("```").next())
        .expect("a first sh block")
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .collect();
    assert_eq!(
        block,
        ["cargo run --release -- render --out out.png", "cargo suite"]
    );
}

#[test]
fn the_install_line_is_the_package_list() {
    let readme = read("README.md");
    let line = readme
        .split("apt-get install -y ")
        .nth(1)
        .expect("an apt-get install line")
        .split("```")
        .next()
        .unwrap()
        .replace("\\\n", " ");
    let words: Vec<String> = line.split_whitespace().map(str::to_string).collect();
    assert_eq!(
        words,
        packages(),
        "README's install line against .ci/packages"
    );
    assert!(packages().contains(&"xvfb".to_string()));
}

#[test]
fn the_alias_and_ci_run_the_suite() {
    let config = read(".cargo/config.toml");
    assert!(
        config.contains(r#"suite = "run --release --quiet --bin vkvol -- suite""#),
        "{config}"
    );
    let ci = read(".ci/run");
    assert!(
        ci.lines().any(|l| l.trim() == "cargo suite"),
        ".ci/run calls the README's command"
    );
}

#[test]
fn the_suite_subcommand_exists_and_takes_cargo_test_arguments() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vkvol"))
        .args(["suite", "--help"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(help.contains("cargo test"), "{help}");
}
