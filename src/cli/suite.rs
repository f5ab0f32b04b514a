//! `vkvol suite` (run as `cargo suite`, the README's second command): the whole test suite on a
//! bare Debian or Ubuntu machine. It asks dpkg which of the packages the tests need
//! (`.ci/packages`, the README's install line) are missing; as root, or with sudo that needs
//! no password, it installs them with apt-get; anywhere else it prints the one command that
//! installs them and stops. Then it runs `cargo test --release` under `xvfb-run -a` (the
//! viewer tests need a display) and exits with its status.

use std::process::Command;

use anyhow::{Context, Result, bail};

/// The packages, one a line (`#` comments), as `.ci/packages` lists them.
const PACKAGES: &str = include_str!("../../.ci/packages");

/// Arguments of `vkvol suite`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Arguments for `cargo test --release` (e.g. `--test cli`).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    cargo_test: Vec<String>,
}

/// The packages the tests need.
pub fn packages() -> Vec<&'static str> {
    PACKAGES
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .collect()
}

/// How this process may run apt-get.
enum Installer {
    /// We are root.
    Root,
    /// `sudo -n` works (no password asked).
    Sudo,
    /// Neither.
    None,
}

fn installer() -> Installer {
    // SAFETY: geteuid has no preconditions and cannot fail.
    #[cfg(unix)]
    if unsafe { libc::geteuid() } == 0 {
        return Installer::Root;
    }
    let sudo = Command::new("sudo")
        .args(["-n", "true"])
        .stdin(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status();
    match sudo {
        Ok(s) if s.success() => Installer::Sudo,
        _ => Installer::None,
    }
}

/// The packages dpkg does not report installed, or `None` where there is no dpkg.
fn missing(packages: &[&'static str]) -> Option<Vec<&'static str>> {
    let out = Command::new("dpkg-query")
        .args(["-W", "-f=${Package} ${db:Status-Status}\n"])
        .args(packages)
        .output()
        .ok()?;
    // dpkg-query exits 1 when a package is unknown to it; its lines still say what it knows.
    let text = String::from_utf8_lossy(&out.stdout);
    let installed: Vec<&str> = text
        .lines()
        .filter_map(|l| l.strip_suffix(" installed"))
        .collect();
    Some(
        packages
            .iter()
            .copied()
            .filter(|p| !installed.contains(p))
            .collect(),
    )
}

/// Runs `program args` (prefixed by `sudo -n` when asked), failing with its name.
fn run_tool(sudo: bool, program: &str, args: &[&str]) -> Result<()> {
    let mut cmd = if sudo {
        let mut c = Command::new("sudo");
        c.arg("-n").arg(program);
        c
    } else {
        Command::new(program)
    };
    let status = cmd
        .args(args)
        .env("DEBIAN_FRONTEND", "noninteractive")
        .status()
        .with_context(|| format!("cannot run {program}"))?;
    if !status.success() {
        bail!("`{program} {}` failed ({status})", args.join(" "));
    }
    Ok(())
}

/// Installs what is missing where it may; else says what to install and fails.
fn ensure_packages() -> Result<()> {
    let wanted = packages();
    let Some(missing) = missing(&wanted) else {
        bail!(
            "no dpkg here: install the equivalents of these Debian packages, then run \
             `xvfb-run -a cargo test --release`: {}",
            wanted.join(" ")
        );
    };
    if missing.is_empty() {
        return Ok(());
    }
    let list = missing.join(" ");
    let sudo = match installer() {
        Installer::Root => false,
        Installer::Sudo => true,
        Installer::None => bail!(
            "the tests need packages that are not installed; install them with:\n  \
             sudo apt-get install -y {list}\nthen run `cargo suite` again"
        ),
    };
    eprintln!("vkvol suite: installing {list}");
    run_tool(sudo, "apt-get", &["update", "-qq"])?;
    let mut args = vec!["install", "-y", "-qq", "--no-install-recommends"];
    args.extend(missing.iter().copied());
    run_tool(sudo, "apt-get", &args)
}

/// Runs `vkvol suite`: fails where packages are missing and cannot be installed, or a test
/// fails.
pub fn run(args: Args) -> Result<()> {
    ensure_packages()?;
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    eprintln!(
        "vkvol suite: xvfb-run -a cargo test --release {}",
        args.cargo_test.join(" ")
    );
    let status = Command::new("xvfb-run")
        .args(["-a", &cargo, "test", "--release"])
        .args(&args.cargo_test)
        .status()
        .context("cannot run xvfb-run")?;
    if !status.success() {
        bail!("cargo test failed ({status})");
    }
    Ok(())
}
