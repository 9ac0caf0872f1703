//! Who may command the robot: iceoryx2 keeps its shared memory under `/dev/shm` and its
//! runtime folder (node and service records, sockets) under `/tmp/iceoryx2`, both created
//! owner-only by iceoryx2 0.10 (files 0600, folders 0700). The first peer to run creates the
//! runtime folder; softworm creates it first, 0750, so it is that user's and every peer must
//! run as that user. A configured group cannot be honoured: iceoryx2 0.10 creates every
//! shared-memory file and socket owner-only (only its `dev_permissions` build opens them, to
//! everyone), so group members could not connect anyway.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;

/// iceoryx2's runtime folder (its default root path on Linux).
pub const RUNTIME_FOLDER: &str = "/tmp/iceoryx2";

/// Ensures the runtime folder exists, belongs to this user and is not open to others:
/// created 0750 when missing; a folder of this user with looser permissions is tightened to
/// 0750; another user's folder is refused (its owner could read and command the robot).
pub fn prepare_runtime_folder(path: &Path) -> Result<(), String> {
    let me = nix_uid();
    match std::fs::symlink_metadata(path) {
        Err(_) => {
            std::fs::create_dir_all(path)
                .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
            std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o750))
                .map_err(|e| format!("cannot set {} to 0750: {e}", path.display()))?;
        }
        Ok(m) => {
            if !m.is_dir() {
                return Err(format!(
                    "{} is not a folder: remove it so iceoryx2 can create its runtime folder",
                    path.display()
                ));
            }
            if m.uid() != me {
                return Err(format!(
                    "{} belongs to user {}, not this user ({me}): every softworm peer must run as one user; \
                     run as that user or remove the folder (and the iox2_ files in /dev/shm)",
                    path.display(),
                    m.uid()
                ));
            }
            if m.mode() & 0o027 != 0 {
                std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o750))
                    .map_err(|e| format!("cannot set {} to 0750: {e}", path.display()))?;
            }
        }
    }
    Ok(())
}

/// This process's user id, from the owner of a file it just made (no libc call: the crate
/// has no unsafe code).
fn nix_uid() -> u32 {
    std::fs::metadata("/proc/self").map_or(0, |m| m.uid())
}

/// Removes, by file name alone (nothing is mapped or parsed beyond the service's name and
/// id), what a relay that died left of `prefix`'s three services and of its node `node`:
/// the services' static and dynamic configs, the node's ports' data segments and its
/// folder. For when iceoryx2's own clean-up cannot run: the shared memory it would read
/// was corrupted. Only for a caller that knows no live daemon serves `prefix` (it holds the
/// prefix's lock). Returns how many files were removed.
pub fn force_remove(prefix: &str, node: Option<&str>) -> usize {
    let root = Path::new(RUNTIME_FOLDER);
    let shm = Path::new("/dev/shm");
    let mut removed = 0;
    let mut rm = |p: &Path| {
        if std::fs::remove_file(p).is_ok() {
            removed += 1;
        }
    };
    let shm_names: Vec<String> = std::fs::read_dir(shm)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().into_string().ok())
                .filter(|n| n.starts_with("iox2_"))
                .collect()
        })
        .unwrap_or_default();
    // The services: `service_name` and `unique_service_id` from their static configs; the
    // dynamic config is `iox2_<hash>_<unique_value << 64 | payload_value>.dynamic`.
    let wanted: Vec<String> = ["state", "events", "command"]
        .iter()
        .map(|s| format!("{prefix}/{s}"))
        .collect();
    if let Ok(dir) = std::fs::read_dir(root.join("services")) {
        for e in dir.filter_map(|e| e.ok()) {
            let name = e.file_name().to_string_lossy().into_owned();
            if !(name.starts_with("iox2_") && name.ends_with(".service")) {
                continue;
            }
            let Ok(text) = std::fs::read_to_string(e.path()) else {
                continue;
            };
            let value = |key: &str| {
                text.lines()
                    .find_map(|l| l.trim().strip_prefix(key))
                    .map(|v| {
                        v.trim()
                            .trim_start_matches('=')
                            .trim()
                            .trim_matches('"')
                            .to_string()
                    })
            };
            if !value("service_name").is_some_and(|n| wanted.contains(&n)) {
                continue;
            }
            let id = match (
                value("payload_value").and_then(|v| v.parse::<u128>().ok()),
                value("unique_value").and_then(|v| v.parse::<u128>().ok()),
            ) {
                (Some(p), Some(u)) => Some((u << 64) | p),
                _ => None,
            };
            if let Some(id) = id {
                let suffix = format!("_{id}.dynamic");
                for n in shm_names.iter().filter(|n| n.ends_with(&suffix)) {
                    rm(&shm.join(n));
                }
            }
            rm(&e.path());
        }
    }
    // The node: its ports' data segments (`iox2_<hash>_<port id>.data`, the port ids from its
    // port tags), then its folder and monitor files.
    if let Some(node) = node.filter(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit())) {
        let nodes = root.join("nodes");
        let dir = nodes.join(node);
        if let Ok(d) = std::fs::read_dir(&dir) {
            for e in d.filter_map(|e| e.ok()) {
                let n = e.file_name().to_string_lossy().into_owned();
                if let Some(port) = n
                    .strip_prefix("iox2_")
                    .and_then(|n| n.strip_suffix(".port_tag"))
                    .filter(|p| p.bytes().all(|b| b.is_ascii_digit()))
                {
                    let suffix = format!("_{port}.data");
                    for s in shm_names.iter().filter(|s| s.ends_with(&suffix)) {
                        rm(&shm.join(s));
                    }
                }
                rm(&e.path());
            }
        }
        let _ = std::fs::remove_dir(&dir);
        for ext in [
            "node_monitor",
            "node_monitor_context",
            "node_monitor_owner_lock",
        ] {
            rm(&nodes.join(format!("iox2_{node}.{ext}")));
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn created_0750_and_tightened() {
        let dir = std::env::temp_dir().join(format!("softworm-ipc-sec-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        prepare_runtime_folder(&dir).unwrap();
        let mode = std::fs::metadata(&dir).unwrap().mode() & 0o777;
        assert_eq!(mode, 0o750);
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        prepare_runtime_folder(&dir).unwrap();
        assert_eq!(std::fs::metadata(&dir).unwrap().mode() & 0o777, 0o750);
        std::fs::remove_dir_all(&dir).unwrap();
        let file = std::env::temp_dir().join(format!("softworm-ipc-file-{}", std::process::id()));
        std::fs::write(&file, "x").unwrap();
        assert!(
            prepare_runtime_folder(&file)
                .unwrap_err()
                .contains("not a folder")
        );
        std::fs::remove_file(&file).unwrap();
    }
}
