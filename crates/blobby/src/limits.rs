//! Limits for untrusted input, set once for the process: the memory budget that every large
//! allocation is checked against before it is made (voxels, decompressed data, meshes read
//! and expanded, scene files), and whether a header may name a data file outside its own
//! folder.
//!
//! The budget defaults to three quarters of the memory this process can still get: the
//! smallest of the memory available (`MemAvailable`), a cgroup's `memory.max` less its
//! usage, and the address-space and data-size limits (`ulimit -v`, `ulimit -d`) less what
//! the process already uses. Where none of these can be read it is 8 GiB.

use crate::grid::human_bytes;
use std::path::{Component, Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Budget when nothing about the machine's memory can be read.
const FALLBACK_BUDGET: u64 = 8 << 30;

/// 0: not set, the default applies.
static BUDGET: AtomicU64 = AtomicU64::new(0);
static DEFAULT_BUDGET: OnceLock<u64> = OnceLock::new();
static ALLOW_OUTSIDE_DATA: AtomicBool = AtomicBool::new(false);

/// An allocation that the memory budget does not allow.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{what} needs {} of memory, more than the memory budget of {} ({}){hint}",
    human_bytes(*needed as f64),
    human_bytes(*budget as f64),
    if *set { "set with --max-memory" } else { "3/4 of the memory available" },
    hint = if *set { "" } else { "; --max-memory sets it" }
)]
pub struct MemoryError {
    /// What the memory is for (`"the voxels of scan.nrrd"`).
    pub what: String,
    /// Bytes the allocation needs.
    pub needed: u64,
    /// The budget it exceeds.
    pub budget: u64,
    /// Whether the budget was set (`--max-memory`) rather than the default.
    pub set: bool,
}

/// Sets the memory budget in bytes (`None`: back to the default). Process-wide.
pub fn set_memory_budget(bytes: Option<u64>) {
    BUDGET.store(bytes.map_or(0, |b| b.max(1)), Ordering::Relaxed);
}

/// The memory budget in bytes: what [`set_memory_budget`] set, else the default.
pub fn memory_budget() -> u64 {
    match BUDGET.load(Ordering::Relaxed) {
        0 => default_memory_budget(),
        b => b,
    }
}

/// The default budget: 3/4 of the memory this process can still get (computed once).
pub fn default_memory_budget() -> u64 {
    *DEFAULT_BUDGET.get_or_init(|| available_memory().map_or(FALLBACK_BUDGET, |a| a / 4 * 3))
}

/// Checks that an allocation of `bytes` fits in the budget; `what` names it for the message.
pub fn check_memory(bytes: u64, what: impl FnOnce() -> String) -> Result<(), MemoryError> {
    let budget = memory_budget();
    if bytes <= budget {
        return Ok(());
    }
    Err(MemoryError {
        what: what(),
        needed: bytes,
        budget,
        set: BUDGET.load(Ordering::Relaxed) != 0,
    })
}

/// [`check_memory`] for `count` elements of `size` bytes each (an overflowing product fails).
pub fn check_elements(
    count: u64,
    size: u64,
    what: impl FnOnce() -> String,
) -> Result<(), MemoryError> {
    check_memory(count.saturating_mul(size), what)
}

/// The same check as an I/O error (kind `OutOfMemory`), for readers whose errors are I/O
/// errors.
pub(crate) fn check_io(bytes: u64, what: impl FnOnce() -> String) -> std::io::Result<()> {
    check_memory(bytes, what).map_err(|e| std::io::Error::new(std::io::ErrorKind::OutOfMemory, e))
}

/// Parses a size: a number of bytes with an optional unit, `K`/`KB`/`KiB`, `M`, `G`, `T`
/// (binary multiples: `4G` is 4 GiB), case-insensitive; `2.5G` is allowed.
pub fn parse_size(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let value: f64 = num
        .parse()
        .map_err(|_| format!("'{text}' is not a size (examples: 4G, 512M, 1000000)"))?;
    let mult: u64 = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1,
        "k" | "kb" | "kib" => 1 << 10,
        "m" | "mb" | "mib" => 1 << 20,
        "g" | "gb" | "gib" => 1 << 30,
        "t" | "tb" | "tib" => 1 << 40,
        other => {
            return Err(format!(
                "unknown size unit '{other}' in '{text}' (use K, M, G or T)"
            ));
        }
    };
    let bytes = value * mult as f64;
    if !bytes.is_finite() || bytes < 1.0 || bytes > u64::MAX as f64 {
        return Err(format!("'{text}' is not a usable size (at least 1 byte)"));
    }
    Ok(bytes as u64)
}

/// Memory the process can still get, from `/proc` and the cgroup (Linux); `None` elsewhere.
fn available_memory() -> Option<u64> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok();
    let mut best = meminfo
        .as_deref()
        .and_then(|m| proc_field(m, "MemAvailable:"))
        .map(|kb| kb.saturating_mul(1024));
    let mut take = |v: Option<u64>| {
        if let Some(v) = v {
            best = Some(best.map_or(v, |b| b.min(v)));
        }
    };
    // cgroup v2: the limit less what the group already uses.
    let read_u64 = |p: &str| {
        std::fs::read_to_string(p)
            .ok()
            .and_then(|s| s.trim().parse::<u64>().ok())
    };
    if let Some(max) = read_u64("/sys/fs/cgroup/memory.max") {
        let used = read_u64("/sys/fs/cgroup/memory.current").unwrap_or(0);
        take(Some(max.saturating_sub(used)));
    }
    // ulimit -v and -d, less what this process already has.
    if let Ok(limits) = std::fs::read_to_string("/proc/self/limits") {
        let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
        let vm = |key: &str| proc_field(&status, key).map_or(0, |kb| kb.saturating_mul(1024));
        if let Some(l) = rlimit(&limits, "Max address space") {
            take(Some(l.saturating_sub(vm("VmSize:"))));
        }
        if let Some(l) = rlimit(&limits, "Max data size") {
            take(Some(l.saturating_sub(vm("VmData:"))));
        }
    }
    best
}

/// The number after `key` in a `/proc` file of `key value kB` lines.
fn proc_field(text: &str, key: &str) -> Option<u64> {
    text.lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}

/// A soft limit of `/proc/self/limits` (`None`: unlimited or not found).
fn rlimit(text: &str, name: &str) -> Option<u64> {
    text.lines()
        .find_map(|l| l.strip_prefix(name))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}

/// Lets headers name data files anywhere (`--allow-outside-data`). Process-wide.
pub fn set_allow_outside_data(allow: bool) {
    ALLOW_OUTSIDE_DATA.store(allow, Ordering::Relaxed);
}

/// Whether headers may name data files outside their own folder.
pub fn allow_outside_data() -> bool {
    ALLOW_OUTSIDE_DATA.load(Ordering::Relaxed)
}

/// Why a file named by a header is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PathError {
    /// The name leaves the header's folder.
    #[error(
        "'{name}' is outside the header's folder ({reason}); only files in the header's folder \
         or below are read unless --allow-outside-data is given"
    )]
    Outside {
        /// The name as the header gives it (escaped).
        name: String,
        /// Why: an absolute path, `..`, a link that leads out.
        reason: &'static str,
    },
}

/// Resolves `name`, a file named inside the header at `header` (a detached NRRD's `data
/// file`, a VTK appended file), against the header's folder, and refuses a name that leaves
/// that folder: absolute, with `..`, or through a symbolic link that leads out (unless
/// [`allow_outside_data`]).
pub fn confined_path(header: &Path, name: &str) -> Result<PathBuf, PathError> {
    let p = Path::new(name);
    let dir = match header.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let joined = match header.parent() {
        _ if p.is_absolute() => p.to_path_buf(),
        Some(d) if !d.as_os_str().is_empty() => d.join(p),
        _ => p.to_path_buf(),
    };
    if allow_outside_data() {
        return Ok(joined);
    }
    let outside = |reason| PathError::Outside {
        name: escape(name),
        reason,
    };
    if p.is_absolute() || p.has_root() {
        // An absolute path is fine when it leads into the folder (blobby's own detached
        // writer names a file elsewhere by its absolute path).
        let inside = match (dir.canonicalize(), joined.canonicalize()) {
            (Ok(d), Ok(f)) => f.starts_with(&d),
            _ => false,
        };
        return if inside {
            Ok(joined)
        } else {
            Err(outside("an absolute path"))
        };
    }
    if p.components()
        .any(|c| matches!(c, Component::ParentDir | Component::Prefix(_)))
    {
        return Err(outside("it goes up with '..'"));
    }
    // A link inside the folder may still lead out: compare the canonical paths of what
    // exists (a missing file is reported by the open that follows).
    if let (Ok(d), Ok(f)) = (dir.canonicalize(), joined.canonicalize()) {
        if !f.starts_with(&d) {
            return Err(outside("a symbolic link leads out of it"));
        }
    }
    Ok(joined)
}

/// Opens `path` for reading if it is a regular file (after links); a FIFO, socket, device
/// or folder is refused at once with `InvalidInput`, never opened (opening a FIFO waits for
/// a writer).
pub fn open_regular(path: &Path) -> std::io::Result<std::fs::File> {
    let kind = |m: &std::fs::Metadata| {
        let t = m.file_type();
        if t.is_file() {
            None
        } else if t.is_dir() {
            Some("a folder")
        } else {
            Some(special_kind(&t))
        }
    };
    let meta = std::fs::metadata(path)?;
    if let Some(k) = kind(&meta) {
        return Err(not_regular(k));
    }
    // Without waiting: a FIFO swapped in after the check opens at once and is refused below
    // (the flag changes nothing for regular files).
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NONBLOCK);
    }
    let file = options.open(path)?;
    // The path may have been swapped between the check and the open.
    if let Some(k) = kind(&file.metadata()?) {
        return Err(not_regular(k));
    }
    Ok(file)
}

fn not_regular(kind: &str) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!("it is {kind}, not a regular file"),
    )
}

#[cfg(unix)]
fn special_kind(t: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if t.is_fifo() {
        "a FIFO"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_block_device() || t.is_char_device() {
        "a device"
    } else {
        "not a file"
    }
}

#[cfg(not(unix))]
fn special_kind(_: &std::fs::FileType) -> &'static str {
    "not a file"
}

/// Longest text from an input file shown in a message, in characters.
pub const MAX_SHOWN: usize = 80;

/// Text from an input file made safe to show: control characters escaped (`\n`, `\u{1b}`)
/// and cut to [`MAX_SHOWN`] characters with `...`.
pub fn escape(text: &str) -> String {
    escape_cut(text, MAX_SHOWN)
}

/// [`escape`], cut to `max` characters.
pub fn escape_cut(text: &str, max: usize) -> String {
    let mut out = String::new();
    for (n, c) in text.chars().enumerate() {
        if n == max {
            out.push_str("...");
            break;
        }
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// [`escape`] for bytes that may not be UTF-8 (invalid sequences shown as U+FFFD).
pub fn escape_bytes(bytes: &[u8]) -> String {
    escape(&String::from_utf8_lossy(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_binary_units() {
        assert_eq!(parse_size("4G").unwrap(), 4 << 30);
        assert_eq!(parse_size("512m").unwrap(), 512 << 20);
        assert_eq!(parse_size("1000").unwrap(), 1000);
        assert_eq!(parse_size("1.5KiB").unwrap(), 1536);
        assert!(parse_size("4X").is_err());
        assert!(parse_size("-1").is_err());
        assert!(parse_size("0").is_err());
        assert!(parse_size("").is_err());
    }

    #[test]
    fn the_default_budget_is_a_share_of_what_is_there() {
        let b = default_memory_budget();
        assert!(b >= 1 << 20, "{b}");
        if let Some(a) = available_memory() {
            assert!(b <= a);
        }
    }

    #[test]
    fn escaping_shows_control_characters_and_cuts() {
        assert_eq!(escape("a\nb\u{1b}[31m"), "a\\nb\\u{1b}[31m");
        let long = "x".repeat(200);
        let e = escape(&long);
        assert_eq!(e.len(), MAX_SHOWN + 3);
        assert!(e.ends_with("..."));
    }

    #[test]
    fn header_names_stay_in_the_folder() {
        let dir = std::env::temp_dir().join(format!("blobby-confine-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        let header = dir.join("h.nhdr");
        assert_eq!(confined_path(&header, "d.raw").unwrap(), dir.join("d.raw"));
        assert_eq!(
            confined_path(&header, "sub/d.raw").unwrap(),
            dir.join("sub/d.raw")
        );
        for bad in [
            "/etc/passwd",
            "../d.raw",
            "sub/../../d.raw",
            "/proc/self/mem",
            "/dev/zero",
        ] {
            assert!(confined_path(&header, bad).is_err(), "{bad}");
        }
        #[cfg(unix)]
        {
            let link = dir.join("out");
            let _ = std::fs::remove_file(&link);
            std::os::unix::fs::symlink("/etc", &link).unwrap();
            assert!(confined_path(&header, "out/passwd").is_err());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
