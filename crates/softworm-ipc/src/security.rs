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
