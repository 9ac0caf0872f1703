//! One daemon per name: an exclusive lock per iceoryx2 prefix and per ROS name (domain,
//! namespace, node) on this machine, taken before anything is actuated or recorded and held
//! for the process's life (the kernel lets go of it when the process ends, however it ends).
//! A second `wormd` with the same prefix or ROS name exits 2 naming the first one's pid.
//! (Another machine on the same ROS domain is caught by the ROS node's duplicate check.)

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::PathBuf;

/// The held locks (released when dropped, or when the process ends).
pub struct Held(#[allow(dead_code)] Vec<File>);

/// This user's lock folder, 0700: systemd's `$RUNTIME_DIRECTORY` (the unit's
/// `RuntimeDirectory=`) or `$XDG_RUNTIME_DIR/softworm`, else `$TMPDIR/softworm-<uid>`.
fn folder() -> Result<PathBuf, String> {
    let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
    let from_env = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    let dir = from_env("RUNTIME_DIRECTORY")
        .or_else(|| from_env("XDG_RUNTIME_DIR").map(|d| d.join("softworm")))
        .unwrap_or_else(|| std::env::temp_dir().join(format!("softworm-{uid}")));
    match std::fs::DirBuilder::new().mode(0o700).create(&dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(format!("cannot create {}: {e}", dir.display())),
    }
    let m = std::fs::metadata(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    if m.uid() != uid {
        return Err(format!(
            "{} belongs to another user: remove it or set TMPDIR",
            dir.display()
        ));
    }
    if m.permissions().mode() & 0o077 != 0 {
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700))
            .map_err(|e| format!("cannot restrict {}: {e}", dir.display()))?;
    }
    Ok(dir)
}

/// A file name for a key (letters, digits, `-` kept; the rest as `_XX`).
fn file_name(key: &str) -> String {
    let mut out = String::new();
    for c in key.chars() {
        if c.is_ascii_alphanumeric() || c == '-' {
            out.push(c);
        } else {
            out.push_str(&format!("_{:02x}", c as u32 & 0xff));
        }
    }
    if out.len() > 200 {
        // Long ROS names: keep it unique and short enough for the file system.
        let h = key.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
        });
        out.truncate(180);
        out.push_str(&format!("-{h:016x}"));
    }
    out + ".lock"
}

/// Takes every lock of `keys` (`(what, key)`, e.g. `("iceoryx2 prefix", "softworm")`), or says
/// which is held and by whom.
pub fn claim(keys: &[(&str, String)]) -> Result<Held, String> {
    let dir = folder()?;
    let mut held = Vec::new();
    for (what, key) in keys {
        let path = dir.join(file_name(key));
        let mut f = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("cannot open {}: {e}", path.display()))?;
        match f.try_lock() {
            Ok(()) => {
                let _ = f.set_len(0);
                let _ = f.rewind();
                let _ = write!(f, "{}", std::process::id());
                let _ = f.flush();
                held.push(f);
            }
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut pid = String::new();
                let _ = f.read_to_string(&mut pid);
                return Err(format!(
                    "another wormd (pid {}) already serves {what} {key}: stop it, or give this one \
                     another name in its config",
                    pid.trim()
                ));
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(format!("cannot lock {}: {e}", path.display()));
            }
        }
    }
    Ok(Held(held))
}
