//! `docgen OUT_DIR`: the files of the .deb that are generated, not committed, written by
//! `cargo xtask package` before cargo-deb packs them:
//!
//! - `man/`: `estimatord.1` and `sim-bus.1`, and one page per subcommand (`estimatord-run.1`,
//!   ...), rendered by clap_mangen;
//! - `completions/`: bash, zsh and fish completions of both binaries, by clap_complete;
//! - `copyright`: the Debian (DEP-5) copyright file, with the texts of LICENSE-MIT and
//!   LICENSE-APACHE.
//!
//! Both command lines are the ones the binaries parse (`estimatord::cli::Cli`,
//! `sim_bus::cli::Cli`), so the pages cannot drift from the flags. docgen depends on the daemon
//! without its `design` feature, as the gateway package builds it.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Command, CommandFactory};
use clap_complete::Shell;

/// The packaged binaries and their command lines.
fn commands() -> [Command; 2] {
    [
        estimatord::cli::Cli::command(),
        sim_bus::cli::Cli::command(),
    ]
}

const MIT: &str = include_str!("../../LICENSE-MIT");
const APACHE: &str = include_str!("../../LICENSE-APACHE");

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [out] = args.as_slice() else {
        eprintln!("usage: docgen OUT_DIR");
        return ExitCode::from(2);
    };
    match generate(Path::new(out)) {
        Ok(files) => {
            eprintln!("docgen: wrote {} files to {out}", files.len());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("docgen: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Writes everything into `out` (emptied first) and returns the files written.
fn generate(out: &Path) -> Result<Vec<PathBuf>> {
    if out.exists() {
        fs::remove_dir_all(out).with_context(|| format!("clear {}", out.display()))?;
    }
    let mut files = Vec::new();
    for cmd in commands() {
        files.extend(man_pages(cmd.clone(), &out.join("man"))?);
        files.extend(completions(cmd, &out.join("completions"))?);
    }
    let copyright = out.join("copyright");
    fs::write(&copyright, debian_copyright()).context("write copyright")?;
    files.push(copyright);
    Ok(files)
}

/// The binary's page and one per visible subcommand (`estimatord-run.1`, ...), which the
/// binary's page refers to; hidden subcommands get none.
fn man_pages(cmd: Command, dir: &Path) -> Result<Vec<PathBuf>> {
    fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let mut cmd = cmd.disable_help_subcommand(true);
    cmd.build();
    let mut files = vec![write_page(cmd.clone(), dir)?];
    for sub in cmd.get_subcommands().filter(|s| !s.is_hide_set()) {
        files.push(write_page(sub.clone(), dir)?);
    }
    Ok(files)
}

fn write_page(cmd: Command, dir: &Path) -> Result<PathBuf> {
    let man = clap_mangen::Man::new(cmd);
    let path = dir.join(man.get_filename());
    let mut roff = Vec::new();
    man.render(&mut roff)
        .with_context(|| format!("render {}", path.display()))?;
    fs::write(&path, roff).with_context(|| format!("write {}", path.display()))?;
    Ok(path)
}

/// `completions/NAME.bash`, `_NAME` (zsh) and `NAME.fish`.
fn completions(mut cmd: Command, dir: &Path) -> Result<Vec<PathBuf>> {
    fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let name = cmd.get_name().to_owned();
    let mut files = Vec::new();
    for (shell, file) in [
        (Shell::Bash, format!("{name}.bash")),
        (Shell::Zsh, format!("_{name}")),
        (Shell::Fish, format!("{name}.fish")),
    ] {
        let mut text = Vec::new();
        clap_complete::generate(shell, &mut cmd, &name, &mut text);
        if text.is_empty() {
            bail!("clap_complete wrote nothing for {name} ({shell})");
        }
        let path = dir.join(file);
        fs::write(&path, text).with_context(|| format!("write {}", path.display()))?;
        files.push(path);
    }
    Ok(files)
}

/// `/usr/share/doc/PACKAGE/copyright` in the machine-readable format (DEP-5).
fn debian_copyright() -> String {
    let holder = MIT
        .lines()
        .find_map(|l| l.strip_prefix("Copyright (c) "))
        .unwrap_or("the estimatord developers");
    format!(
        "Format: https://www.debian.org/doc/packaging-manuals/copyright-format/1.0/\n\
         Upstream-Name: estimatord\n\
         Source: {repository}\n\
         \n\
         Files: *\n\
         Copyright: {holder}\n\
         License: MIT or Apache-2.0\n\
         \n\
         License: MIT\n\
         {mit}\n\
         License: Apache-2.0\n\
         {apache}",
        repository = env!("CARGO_PKG_REPOSITORY"),
        mit = license_paragraph(MIT),
        apache = license_paragraph(APACHE),
    )
}

/// A license text as a DEP-5 continuation: each line indented by one space, empty lines as ` .`.
fn license_paragraph(text: &str) -> String {
    text.lines()
        .map(|l| {
            if l.trim().is_empty() {
                " .\n".to_owned()
            } else {
                format!(" {}\n", l.trim_end())
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("docgen-test-{name}-{}", std::process::id()))
    }

    #[test]
    fn pages_and_completions_come_from_the_real_command_lines() {
        let out = scratch("all");
        let files = generate(&out).unwrap();
        let read = |p: &str| fs::read_to_string(out.join(p)).unwrap();
        let main_page = read("man/estimatord.1");
        assert!(main_page.starts_with(".ie") || main_page.contains(".TH estimatord"));
        for sub in ["run", "replay", "check"] {
            assert!(
                main_page.contains(&format!("estimatord\\-{sub}(1)")),
                "{sub}"
            );
            assert!(
                out.join(format!("man/estimatord-{sub}.1")).is_file(),
                "{sub}"
            );
        }
        assert!(read("man/estimatord-run.1").contains("output\\-bus"));
        assert!(read("man/sim-bus.1").contains(".TH sim-bus"));
        assert!(read("man/sim-bus-run.1").contains("realtime"));
        // Every page a page refers to is there.
        for sub in ["run", "list", "show"] {
            assert!(read("man/sim-bus.1").contains(&format!("sim\\-bus\\-{sub}(1)")));
            assert!(out.join(format!("man/sim-bus-{sub}.1")).is_file(), "{sub}");
        }
        assert!(read("completions/estimatord.bash").contains("replay"));
        assert!(read("completions/_sim-bus").starts_with("#compdef sim-bus"));
        assert!(read("completions/sim-bus.fish").contains("scenario"));
        assert!(files.iter().all(|f| f.is_file()));
        fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn copyright_is_dep5_with_both_licence_texts() {
        let text = debian_copyright();
        assert!(text.starts_with("Format: https://www.debian.org/doc/packaging-manuals/"));
        assert!(text.contains("\nCopyright: 2026 the estimatord developers\n"));
        assert!(text.contains("\nLicense: MIT\n Copyright (c) 2026"));
        assert!(text.contains("\nLicense: Apache-2.0\n"));
        assert!(text.contains(" END OF TERMS AND CONDITIONS"));
        // Every line of a license paragraph is a continuation line; one blank line ends it.
        let body = text.split("\nLicense: MIT\n").nth(1).unwrap();
        let (mit, apache) = body.split_once("\n\nLicense: Apache-2.0\n").unwrap();
        assert!(
            mit.lines()
                .chain(apache.lines())
                .all(|l| l.starts_with(' '))
        );
    }
}
