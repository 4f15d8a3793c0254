//! The guest kernel: Debian's own `linux-image-amd64` kernel, fetched with
//! `apt-get download`, unpacked with `dpkg -x` and indexed with `depmod -b`.
//! The unpacked tree is cached under `target/vcan-vm/kernel/<package>/` and
//! re-used; it is refreshed only when the distribution's kernel changes.

use std::collections::HashMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};

use super::debs;
use crate::util;

/// The meta-package whose dependency names the current kernel package.
const META_PACKAGE: &str = "linux-image-amd64";

#[derive(Debug)]
pub struct Kernel {
    /// e.g. `6.1.0-58-amd64`.
    pub version: String,
    /// What qemu's `-kernel` boots: the uncompressed `vmlinux` where possible, else `vmlinuz`.
    pub image: PathBuf,
    modules_dir: PathBuf,
    /// Module name (normalised, `-` as `_`) -> path relative to `modules_dir`.
    paths: HashMap<String, String>,
    /// Module name -> names of the modules it needs.
    deps: HashMap<String, Vec<String>>,
    builtin: Vec<String>,
}

/// Fetches (or re-uses) the kernel under `cache_dir`.
pub fn ensure(cache_dir: &Path) -> Result<Kernel> {
    let kernel_dir = cache_dir.join("kernel");
    let package = match kernel_package() {
        Ok(package) => package,
        Err(err) => {
            // Offline, or no apt lists: fall back to a kernel fetched earlier.
            let cached = newest_cached(&kernel_dir).with_context(|| {
                format!(
                    "cannot find the kernel package ({err:#}) and none is cached in {}",
                    kernel_dir.display()
                )
            })?;
            eprintln!("vcan-run: using cached {cached} ({err:#})");
            cached
        }
    };
    let version = package
        .strip_prefix("linux-image-")
        .with_context(|| format!("unexpected kernel package name `{package}`"))?
        .to_owned();
    let root = kernel_dir.join(&package);
    if !debs::is_complete(&root) {
        fetch(&kernel_dir, &package, &version, &root)?;
    }
    Kernel::load(&root, &version)
}

/// The package `linux-image-amd64` depends on, e.g. `linux-image-6.1.0-58-amd64`.
fn kernel_package() -> Result<String> {
    let out = util::output(Command::new("apt-cache").args(["depends", META_PACKAGE]))?;
    parse_depends(&out)
        .with_context(|| format!("no linux-image dependency in `apt-cache depends {META_PACKAGE}`"))
}

fn parse_depends(apt_cache_depends: &str) -> Option<String> {
    apt_cache_depends
        .lines()
        .filter_map(|l| l.trim().strip_prefix("Depends:"))
        .map(str::trim)
        .find(|dep| dep.starts_with("linux-image-") && *dep != META_PACKAGE)
        .map(str::to_owned)
}

fn newest_cached(kernel_dir: &Path) -> Option<String> {
    let mut cached: Vec<(std::time::SystemTime, String)> = fs::read_dir(kernel_dir)
        .ok()?
        .filter_map(Result::ok)
        .filter(|e| debs::is_complete(&e.path()))
        .filter_map(|e| {
            let modified = e.metadata().and_then(|m| m.modified()).ok()?;
            Some((modified, e.file_name().to_string_lossy().into_owned()))
        })
        .collect();
    cached.sort();
    cached.pop().map(|(_, name)| name)
}

fn fetch(kernel_dir: &Path, package: &str, version: &str, root: &Path) -> Result<()> {
    eprintln!(
        "vcan-run: fetching {package} (once; cached in {})",
        kernel_dir.display()
    );
    debs::unpack(root, &[package], |tree, debs| {
        util::run(Command::new("depmod").arg("-b").arg(tree).arg(version))?;
        if let Some(deb) = debs.first() {
            fs::rename(deb, tree.join("package.deb"))?;
        }
        Ok(())
    })
}

impl Kernel {
    fn load(root: &Path, version: &str) -> Result<Self> {
        let vmlinuz = root.join("boot").join(format!("vmlinuz-{version}"));
        if !vmlinuz.exists() {
            bail!("{} is missing from the kernel package", vmlinuz.display());
        }
        let image = match uncompressed_image(root, version, &vmlinuz) {
            Ok(vmlinux) => vmlinux,
            Err(err) => {
                eprintln!("vcan-run: booting the compressed kernel (slower): {err:#}");
                vmlinuz
            }
        };
        let modules_dir = ["lib/modules", "usr/lib/modules"]
            .iter()
            .map(|d| root.join(d).join(version))
            .find(|d| d.join("modules.dep").exists())
            .with_context(|| format!("no modules.dep for {version} under {}", root.display()))?;
        let dep_text = fs::read_to_string(modules_dir.join("modules.dep"))?;
        let (paths, deps) = parse_modules_dep(&dep_text);
        let builtin = fs::read_to_string(modules_dir.join("modules.builtin"))
            .unwrap_or_default()
            .lines()
            .map(module_name)
            .collect();
        Ok(Self {
            version: version.to_owned(),
            image,
            modules_dir,
            paths,
            deps,
            builtin,
        })
    }

    /// The `.ko` files to `insmod`, in load order (dependencies first), for
    /// `wanted` and everything they need. Built-in modules are left out.
    pub fn modules_in_load_order(&self, wanted: &[&str]) -> Result<Vec<PathBuf>> {
        let mut order: Vec<String> = Vec::new();
        for name in wanted {
            self.visit(&normalise(name), &mut order, 0)?;
        }
        order
            .iter()
            .map(|name| {
                let rel = self
                    .paths
                    .get(name)
                    .with_context(|| format!("module `{name}` has no path in modules.dep"))?;
                if !rel.ends_with(".ko") {
                    bail!("module {rel} is compressed; the initramfs loader needs plain .ko files");
                }
                Ok(self.modules_dir.join(rel))
            })
            .collect()
    }

    fn visit(&self, name: &str, order: &mut Vec<String>, depth: usize) -> Result<()> {
        if depth > 64 {
            bail!("module dependency cycle at {name}");
        }
        if order.iter().any(|n| n == name) || self.builtin.iter().any(|n| n == name) {
            return Ok(());
        }
        let Some(needs) = self.deps.get(name) else {
            bail!("kernel {} has no module `{name}`", self.version);
        };
        for dep in needs {
            self.visit(dep, order, depth + 1)?;
        }
        order.push(name.to_owned());
        Ok(())
    }
}

/// The kernel as a plain ELF `vmlinux`, extracted once next to the package tree.
///
/// Under TCG, the bzImage's own xz decompression takes about 4 of a boot's 9
/// seconds. A kernel built with `CONFIG_PVH=y` (Debian's is) carries a PVH entry
/// note, so qemu can boot the uncompressed ELF directly and skip that step.
fn uncompressed_image(root: &Path, version: &str, vmlinuz: &Path) -> Result<PathBuf> {
    let vmlinux = root.join("vmlinux");
    if vmlinux.exists() {
        return Ok(vmlinux);
    }
    let config =
        fs::read_to_string(root.join("boot").join(format!("config-{version}"))).unwrap_or_default();
    if !config.lines().any(|l| l == "CONFIG_PVH=y") {
        bail!("the kernel has no PVH entry point (CONFIG_PVH)");
    }
    let bz_image = fs::read(vmlinuz)?;
    const XZ_MAGIC: &[u8] = b"\xfd7zXZ\x00";
    let at = bz_image
        .windows(XZ_MAGIC.len())
        .position(|w| w == XZ_MAGIC)
        .context("no xz stream in the bzImage")?;
    let payload = bz_image.get(at..).context("xz offset past the end")?;
    let mut xz = Command::new("xz")
        .args(["--decompress", "--stdout", "--single-stream"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .context("could not start xz")?;
    let mut stdin = xz.stdin.take().context("xz has no stdin")?;
    let payload = payload.to_vec();
    // Feed from a thread: xz's output pipe would otherwise fill and deadlock us.
    let feeder = std::thread::spawn(move || stdin.write_all(&payload));
    let out = xz.wait_with_output()?;
    let _ = feeder.join();
    if !out.status.success() || !out.stdout.starts_with(b"\x7fELF") {
        bail!(
            "xz could not unpack the kernel ({})",
            util::describe_status(out.status)
        );
    }
    let partial = root.join(format!("vmlinux.partial-{}", std::process::id()));
    fs::write(&partial, &out.stdout)?;
    fs::rename(&partial, &vmlinux)?;
    Ok(vmlinux)
}

type ModulePaths = HashMap<String, String>;
type ModuleDeps = HashMap<String, Vec<String>>;

/// Parses `kernel/fs/9p/9p.ko: kernel/fs/netfs/netfs.ko kernel/net/9p/9pnet.ko`.
fn parse_modules_dep(text: &str) -> (ModulePaths, ModuleDeps) {
    let mut paths = HashMap::new();
    let mut deps = HashMap::new();
    for line in text.lines() {
        let Some((module, needs)) = line.split_once(':') else {
            continue;
        };
        let name = module_name(module);
        paths.insert(name.clone(), module.trim().to_owned());
        deps.insert(name, needs.split_whitespace().map(module_name).collect());
    }
    (paths, deps)
}

/// `kernel/net/can/can-raw.ko` -> `can_raw` (modprobe treats `-` and `_` alike).
fn module_name(path: &str) -> String {
    let file = path.trim().rsplit('/').next().unwrap_or_default();
    let stem = file.split(".ko").next().unwrap_or(file);
    normalise(stem)
}

fn normalise(name: &str) -> String {
    name.replace('-', "_")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kernel_package_comes_from_the_meta_package() {
        let out = "linux-image-amd64\n  Depends: linux-image-6.1.0-58-amd64\n";
        assert_eq!(
            parse_depends(out).as_deref(),
            Some("linux-image-6.1.0-58-amd64")
        );
        assert_eq!(parse_depends("linux-image-amd64\n"), None);
    }

    #[test]
    fn modules_load_after_their_dependencies() {
        let dep = "kernel/fs/9p/9p.ko: kernel/fs/netfs/netfs.ko kernel/net/9p/9pnet.ko\n\
                   kernel/fs/netfs/netfs.ko:\n\
                   kernel/net/9p/9pnet.ko:\n\
                   kernel/net/9p/9pnet_virtio.ko: kernel/net/9p/9pnet.ko kernel/drivers/virtio/virtio.ko\n\
                   kernel/net/can/can-raw.ko: kernel/net/can/can.ko\n\
                   kernel/net/can/can.ko:\n";
        let (paths, deps) = parse_modules_dep(dep);
        let kernel = Kernel {
            version: "test".into(),
            image: PathBuf::new(),
            modules_dir: PathBuf::from("/m"),
            paths,
            deps,
            builtin: vec!["virtio".into()],
        };
        let order = kernel
            .modules_in_load_order(&["9p", "9pnet_virtio", "can-raw"])
            .unwrap();
        let names: Vec<String> = order
            .iter()
            .map(|p| module_name(&p.to_string_lossy()))
            .collect();
        assert_eq!(
            names,
            ["netfs", "9pnet", "9p", "9pnet_virtio", "can", "can_raw"]
        );
        assert!(kernel.modules_in_load_order(&["nope"]).is_err());
    }
}
