//! iceoryx2 node setup. Every process builds its iceoryx2 configuration here, so that one
//! environment variable, `PITCHCAM_IPC_PREFIX`, isolates a whole pipeline's shared memory
//! (tests run pipelines in parallel that never see each other).

use std::fs::File;
use std::io::{Read, Write};
use std::os::unix::ffi::OsStrExt as _;
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, NodeCreationFailure};
use iceoryx2::prelude::{FileName, NodeName, SemanticString, ipc};
use nix::fcntl::{Flock, FlockArg};

/// The environment variable that sets the iceoryx2 file prefix.
pub const PREFIX_ENV: &str = "PITCHCAM_IPC_PREFIX";
/// The prefix when the variable is not set.
pub const DEFAULT_PREFIX: &str = "pitchcam_";

/// Why a node could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum NodeSetupError {
    #[error("{PREFIX_ENV}={prefix:?} is not a valid file-name prefix")]
    InvalidPrefix { prefix: String },
    #[error("{name:?} is not a valid node name")]
    InvalidNodeName { name: String },
    #[error("cannot create iceoryx2 node {name}: {source:?}")]
    Create {
        name: String,
        source: NodeCreationFailure,
    },
}

/// The iceoryx2 prefix in force for this process.
pub fn prefix() -> String {
    std::env::var(PREFIX_ENV)
        .ok()
        .filter(|p| !p.is_empty())
        .unwrap_or_else(|| DEFAULT_PREFIX.to_owned())
}

/// Creates this process's node under the prefix in force. iceoryx2 then handles SIGINT and
/// SIGTERM: waits return a termination request instead of the process dying mid-sample.
pub fn node(name: &str) -> Result<Node<ipc::Service>, NodeSetupError> {
    node_with_prefix(name, &prefix())
}

fn config_for(prefix: &str) -> Result<Config, NodeSetupError> {
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|_| NodeSetupError::InvalidPrefix {
            prefix: prefix.to_owned(),
        })?;
    Ok(config)
}

/// Why a pipeline may not start.
#[derive(Debug, thiserror::Error)]
pub enum ClaimError {
    #[error(
        "another pipeline is running on camera {camera} with {PREFIX_ENV}={prefix:?}: pitchcam run, pid {pid}; stop it first, or use another camera id or prefix"
    )]
    Busy {
        camera: String,
        prefix: String,
        pid: i32,
    },
    #[error(transparent)]
    Node(#[from] NodeSetupError),
    #[error("cannot lock {path}: {source}")]
    Lock {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// What [`claim_pipeline`] found and cleaned.
#[derive(Debug)]
pub struct Claim {
    /// The supervisor's node. Declared before `_release`, so that it is gone (when nothing
    /// else holds it) by the time `_release` sweeps the prefix.
    node: Node<ipc::Service>,
    /// Nodes of dead processes (a killed pipeline) whose resources were removed.
    pub dead_nodes_cleaned: u64,
    _release: Release,
}

/// What a claim gives back last, after its node: the prefix's leftovers, and the lock.
#[derive(Debug)]
struct Release {
    lock: Option<(PathBuf, Flock<File>)>,
    prefix: String,
}

impl Claim {
    /// The supervisor's node, which holds the live boards.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Removes what processes that died left in shared memory: their nodes, and their ports
    /// and tags in the services they used. Called when a worker dies, while the services it
    /// used are still open (a tag of a service that is gone can no longer be cleaned);
    /// returns the nodes removed and those that could not be.
    pub fn clean_dead_nodes(&self) -> (u64, u64) {
        let hung = remove_services_hung_in_creation(&self._release.prefix);
        if hung > 0 {
            tracing::info!(
                services = hung,
                "removed services that processes killed while creating them left half-made"
            );
        }
        let cleaned = self.node.try_cleanup_dead_nodes();
        (cleaned.cleanups, cleaned.failed_cleanups)
    }
}

impl Drop for Claim {
    fn drop(&mut self) {
        // A worker killed during the run leaves its node behind, and with it a tag for each
        // service it used: those of services that no live process touched again (the
        // director's programme, when no director runs) are not cleaned by anyone else.
        let cleaned = self.node.try_cleanup_dead_nodes();
        if cleaned.cleanups > 0 {
            tracing::debug!(
                nodes = cleaned.cleanups,
                "removed the shared-memory leftovers of processes that died during the run"
            );
        }
        // Then the node drops, and `_release`.
    }
}

impl Drop for Release {
    fn drop(&mut self) {
        let removed = remove_leftovers_if_unused(&self.prefix);
        if removed > 0 {
            tracing::debug!(
                files = removed,
                prefix = %self.prefix,
                "removed shared-memory files of the prefix that no live node owned"
            );
        }
        // Unlinked while still locked: a supervisor that opened the file meanwhile finds it
        // locked, then stale (and tries again on its next start).
        if let Some((path, lock)) = self.lock.take() {
            let _ = std::fs::remove_file(&path);
            drop(lock);
        }
    }
}

/// The lock file of a camera id under a prefix.
fn lock_path(prefix: &str, camera: &str) -> PathBuf {
    std::env::temp_dir().join(format!("pitchcam-{prefix}{camera}.lock"))
}

/// Claims a camera id for one pipeline under the prefix in force, with an exclusive lock on
/// a file named after both (the kernel releases it when the holder dies, however it dies):
/// refused while another live pipeline holds it, naming its pid. Then the leftovers of dead
/// processes are removed, as iceoryx2's dead-node clean-up allows.
pub fn claim_pipeline(camera: &str) -> Result<Claim, ClaimError> {
    let prefix = prefix();
    let path = lock_path(&prefix, camera);
    let lock_error = |source: std::io::Error| ClaimError::Lock {
        path: path.clone(),
        source,
    };
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(lock_error)?;
    let mut lock = match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
        Ok(lock) => lock,
        Err((mut file, nix::errno::Errno::EWOULDBLOCK)) => {
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            return Err(ClaimError::Busy {
                camera: camera.to_owned(),
                prefix,
                pid: text.trim().parse().unwrap_or(0),
            });
        }
        Err((_, errno)) => return Err(lock_error(std::io::Error::from(errno))),
    };
    lock.set_len(0).map_err(lock_error)?;
    write!(lock, "{}", std::process::id()).map_err(lock_error)?;
    lock.flush().map_err(lock_error)?;
    // A prefix no process uses any more starts clean, whatever its last pipeline left.
    let removed = remove_leftovers_if_unused(&prefix);
    if removed > 0 {
        tracing::info!(
            files = removed,
            "removed the shared-memory files of processes that died under the prefix"
        );
    }
    let name = format!("pitchcam-run:{camera}");
    let node = node_with_prefix(&name, &prefix)?;
    remove_services_hung_in_creation(&prefix);
    let cleaned = node.try_cleanup_dead_nodes();
    tighten_counter_files(&prefix);
    Ok(Claim {
        node,
        dead_nodes_cleaned: cleaned.cleanups,
        _release: Release {
            lock: Some((path, lock)),
            prefix,
        },
    })
}

/// Creates a node under an explicit prefix (benchmarks and tests that isolate themselves).
pub fn node_with_prefix(name: &str, prefix: &str) -> Result<Node<ipc::Service>, NodeSetupError> {
    let config = config_for(prefix)?;
    let node_name = NodeName::new(name).map_err(|_| NodeSetupError::InvalidNodeName {
        name: name.to_owned(),
    })?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .create::<ipc::Service>()
        .map_err(|source| NodeSetupError::Create {
            name: name.to_owned(),
            source,
        })?;
    // The node counter a first node creates is world-writable: every process makes it
    // owner-only, supervised or not.
    tighten_counter_files(prefix);
    Ok(node)
}

/// Where iceoryx2 keeps its shared-memory segments on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// A frames publisher's memory that `/dev/shm` has no room for.
#[derive(Debug, thiserror::Error)]
#[error(
    "shared memory: {what} needs {needed_mb:.1} MB in {dir}, which has {free_mb:.1} MB free (in a container, give it more with --shm-size; or fewer frame readers, or smaller frames)"
)]
pub struct ShmShortfall {
    pub what: String,
    pub dir: String,
    pub needed_mb: f64,
    pub free_mb: f64,
}

/// Checks that `dir` has `needed` bytes free for `what`, before iceoryx2 tries to map them
/// (and fails deep inside with an enum, or later with a SIGBUS when a tmpfs runs out).
pub fn check_shm_room(dir: &str, needed: u64, what: &str) -> Result<(), ShmShortfall> {
    let Ok(s) = nix::sys::statvfs::statvfs(dir) else {
        // No such file system to ask: iceoryx2 says what it finds.
        return Ok(());
    };
    // Both u64 here; c_ulong and fsblkcnt_t are narrower on other targets.
    #[allow(clippy::unnecessary_cast)]
    let free = s.blocks_available() as u64 * s.fragment_size() as u64;
    if needed > free {
        return Err(ShmShortfall {
            what: what.to_owned(),
            dir: dir.to_owned(),
            needed_mb: needed as f64 / 1e6,
            free_mb: free as f64 / 1e6,
        });
    }
    Ok(())
}

/// Makes every file this process creates from now on owner-only (umask 077): iceoryx2's
/// shared-memory segments and management files among them, which would otherwise follow the
/// user's umask (one of them was left world-writable, 0666).
pub fn owner_only_files() {
    nix::sys::stat::umask(nix::sys::stat::Mode::from_bits_truncate(0o077));
}

/// iceoryx2's per-prefix node counter, a 16-byte file it keeps on purpose across runs and
/// creates readable and writable by everyone.
fn counter_files(prefix: &str) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.starts_with(prefix) && name.ends_with(".global_mgmt")
        })
        .map(|e| e.path())
        .collect()
}

/// Makes iceoryx2's node counter of `prefix` owner-only, like every other file of ours.
pub fn tighten_counter_files(prefix: &str) {
    use std::os::unix::fs::PermissionsExt as _;
    for path in counter_files(prefix) {
        if let Err(e) = std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)) {
            tracing::debug!(path = %path.display(), error = %e, "cannot make it owner-only");
        }
    }
}

/// Removes every iceoryx2 file of `prefix`, in `/dev/shm` and under iceoryx2's root, once no
/// node lives under it any more (a dead node does not count; one in any other state does):
/// nothing of a prefix outlives its last pipeline. iceoryx2's dead-node clean-up misses what
/// a process killed while it built a port leaves: a listener's event files made before the
/// listener is entered in its service are in no record the clean-up reads (iceoryx2 0.10).
/// Only files older than the check are touched, so a node born meanwhile keeps its own; the
/// node counter goes too (its next node creates it anew). Returns the files removed.
pub fn remove_leftovers_if_unused(prefix: &str) -> usize {
    let Ok(config) = config_for(prefix) else {
        return 0;
    };
    let checked = std::time::SystemTime::now();
    let mut live = 0;
    let listed = Node::<ipc::Service>::list(&config, |state| {
        if !matches!(state, iceoryx2::node::NodeState::Dead(_)) {
            live += 1;
        }
        iceoryx2::prelude::CallbackProgression::Continue
    });
    if listed.is_err() || live > 0 {
        return 0;
    }
    let root = std_path(config.global.root_path());
    let mut removed = 0;
    for dir in [PathBuf::from(SHM_DIR), root] {
        removed += remove_prefixed(&dir, prefix, checked);
    }
    removed
}

/// Removes every iceoryx2 file of its prefix when dropped, once no node lives under it
/// ([`remove_leftovers_if_unused`]): for a prefix of one's own (a test's, say), declared
/// before the prefix's first node so that it is dropped after the last.
#[derive(Debug)]
#[must_use = "the files are removed when this is dropped"]
pub struct LeftoversRemoved(String);

impl LeftoversRemoved {
    pub fn on_drop(prefix: &str) -> Self {
        Self(prefix.to_owned())
    }
}

impl Drop for LeftoversRemoved {
    fn drop(&mut self) {
        remove_leftovers_if_unused(&self.0);
    }
}

/// An iceoryx2 path as the standard library's.
fn std_path(path: &iceoryx2::prelude::Path) -> PathBuf {
    PathBuf::from(std::ffi::OsStr::from_bytes(path.as_bytes()))
}

/// Removes the static configurations of services whose creator died while making them, and
/// returns how many. iceoryx2 0.10 writes a service's static configuration locked
/// (owner-writable) and makes it read-only when done; a creator killed in between leaves a
/// file that every later open waits on and refuses (`HangsInCreation`), and that its
/// dead-node clean-up cannot read. A creator tags the service in its node's folder before it
/// writes the file, so one is taken as hung when it is still locked, no node that is not
/// dead tags its service, and it has been locked longer than iceoryx2's creation timeout
/// (after which an opener calls it hung too).
pub fn remove_services_hung_in_creation(prefix: &str) -> usize {
    use std::os::unix::fs::PermissionsExt as _;
    let Ok(config) = config_for(prefix) else {
        return 0;
    };
    let global = &config.global;
    let (node_dir, service_dir) = (
        std_path(&global.node_dir()),
        std_path(&global.service_dir()),
    );
    let text = |f: &FileName| String::from_utf8_lossy(f.as_bytes()).into_owned();
    let tag_suffix = text(&global.node.service_tag_suffix);
    let config_suffix = text(&global.service.static_config_storage_suffix);
    let mut not_dead = Vec::new();
    let listed = Node::<ipc::Service>::list(&config, |state| {
        use iceoryx2::node::{NodeState, NodeView as _};
        match state {
            NodeState::Alive(view) => not_dead.push(view.id().value()),
            NodeState::Inaccessible(id) | NodeState::Undefined(id) => not_dead.push(id.value()),
            NodeState::Dead(_) => {}
        }
        iceoryx2::prelude::CallbackProgression::Continue
    });
    if listed.is_err() {
        return 0;
    }
    // The services the nodes that may still be making one have tagged, by hash.
    let names = |dir: &Path| -> Vec<String> {
        std::fs::read_dir(dir)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect()
    };
    let tagged: std::collections::HashSet<String> = not_dead
        .iter()
        .flat_map(|id| names(&node_dir.join(id.to_string())))
        .filter_map(|n| {
            Some(
                n.strip_prefix(prefix)?
                    .strip_suffix(&tag_suffix)?
                    .to_owned(),
            )
        })
        .collect();
    let mut removed = 0;
    for name in names(&service_dir) {
        let Some(hash) = name
            .strip_prefix(prefix)
            .and_then(|n| n.strip_suffix(&config_suffix))
        else {
            continue;
        };
        let path = service_dir.join(&name);
        let hung = !tagged.contains(hash)
            && std::fs::metadata(&path).is_ok_and(|m| {
                m.permissions().mode() & 0o200 != 0
                    && m.modified()
                        .ok()
                        .and_then(|t| t.elapsed().ok())
                        .is_some_and(|age| age > global.creation_timeout)
            });
        if hung && std::fs::remove_file(&path).is_ok() {
            tracing::debug!(path = %path.display(), "removed a service hung in creation");
            removed += 1;
        }
    }
    removed
}

/// Removes the files named `prefix*` under `dir`, at any depth, last modified before
/// `before`; then the folders they leave empty (iceoryx2 names a node's folder by its id
/// alone). Returns the files removed.
fn remove_prefixed(dir: &Path, prefix: &str, before: std::time::SystemTime) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut removed = 0;
    for entry in entries.flatten() {
        let Ok(kind) = entry.file_type() else {
            continue;
        };
        let path = entry.path();
        if kind.is_dir() {
            let inside = remove_prefixed(&path, prefix, before);
            if inside > 0 {
                // Fails, as it should, while anything else is left in it.
                let _ = std::fs::remove_dir(&path);
            }
            removed += inside;
        } else if entry.file_name().to_string_lossy().starts_with(prefix)
            && entry
                .metadata()
                .and_then(|m| m.modified())
                .is_ok_and(|t| t < before)
            && std::fs::remove_file(&path).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, SystemTime};

    /// A file with the given modification time.
    fn plant(path: &Path, modified: SystemTime) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let file = File::create(path).unwrap();
        file.set_modified(modified).unwrap();
    }

    #[test]
    fn a_prefix_is_swept_once_its_last_node_is_gone_and_only_of_files_older_than_that() {
        let prefix = format!("pcsweep_{}_", std::process::id());
        let root = PathBuf::from("/tmp/iceoryx2");
        let past = SystemTime::now() - Duration::from_secs(60);
        let future = SystemTime::now() + Duration::from_secs(3600);
        // What a listener killed half-built leaves, and a node folder named by its id alone.
        let stale = [
            PathBuf::from(SHM_DIR).join(format!("{prefix}abc_123.event_mgmt")),
            root.join(format!("{prefix}123.event")),
            root.join(format!(
                "nodes/pcsweep-node-{}/{prefix}1.port_tag",
                std::process::id()
            )),
        ];
        // Another prefix's file, and one of ours made after the check (a node being born).
        let kept = [
            PathBuf::from(SHM_DIR)
                .join(format!("pcsweepother_{}_x.event_mgmt", std::process::id())),
            PathBuf::from(SHM_DIR).join(format!("{prefix}newborn.event_mgmt")),
        ];
        for path in &stale {
            plant(path, past);
        }
        plant(&kept[0], past);
        plant(&kept[1], future);

        // A real node under the prefix, with a real event service and listener of its own.
        let node = node_with_prefix("sweep-test", &prefix).unwrap();
        let service = node
            .service_builder(&"pcsweep/event".try_into().unwrap())
            .event()
            .open_or_create()
            .unwrap();
        let listener = service.listener_builder().create().unwrap();
        assert_eq!(remove_leftovers_if_unused(&prefix), 0, "a node lives");
        assert!(stale.iter().chain(&kept).all(|p| p.exists()));

        drop(listener);
        drop(service);
        drop(node);
        // iceoryx2's node counter of the prefix goes too.
        assert_eq!(counter_files(&prefix).len(), 1);
        assert_eq!(remove_leftovers_if_unused(&prefix), stale.len() + 1);
        assert_eq!(counter_files(&prefix), Vec::<PathBuf>::new());
        for path in &stale {
            assert!(!path.exists(), "{} left", path.display());
        }
        assert!(
            !stale[2].parent().unwrap().exists(),
            "the emptied node folder stays"
        );
        for path in &kept {
            assert!(path.exists(), "{} removed", path.display());
            std::fs::remove_file(path).unwrap();
        }
    }

    /// Set in the child of the hung-service test: the prefix it creates its service under.
    const CHILD_PREFIX_ENV: &str = "PITCHCAM_IPC_TEST_CHILD_PREFIX";
    const HUNG_SERVICE: &str = "pcsweep/hung";

    /// The child of the test below (run alone, it does nothing): creates a node and a
    /// service, says so, and waits to be killed.
    #[test]
    fn child_that_creates_a_service_and_waits_to_be_killed() {
        let Ok(prefix) = std::env::var(CHILD_PREFIX_ENV) else {
            return;
        };
        let node = node_with_prefix("hung-child", &prefix).unwrap();
        let _service = node
            .service_builder(&HUNG_SERVICE.try_into().unwrap())
            .event()
            .open_or_create()
            .unwrap();
        println!("ready");
        std::thread::sleep(Duration::from_secs(60));
    }

    #[test]
    fn a_service_left_locked_by_a_killed_creator_is_removed_and_can_be_made_again() {
        use std::io::BufRead as _;
        use std::os::unix::fs::PermissionsExt as _;
        let prefix = format!("pchung_{}_", std::process::id());
        let mut child = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "ipc::tests::child_that_creates_a_service_and_waits_to_be_killed",
                "--nocapture",
            ])
            .env(CHILD_PREFIX_ENV, &prefix)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
        assert!(lines.any(|l| l.is_ok_and(|l| l.contains("ready"))));
        child.kill().unwrap();
        child.wait().unwrap();

        // What iceoryx2 leaves of a creator killed before its last step: the static
        // configuration written but still owner-writable (locked).
        let config = config_for(&prefix).unwrap();
        let made = files_of(&prefix, &[std_path(&config.global.service_dir())]);
        assert_eq!(made.len(), 1, "{made:?}");
        std::fs::set_permissions(&made[0], std::fs::Permissions::from_mode(0o600)).unwrap();

        let node = node_with_prefix("hung-parent", &prefix).unwrap();
        let name = HUNG_SERVICE.try_into().unwrap();
        let open = node.service_builder(&name).event().open_or_create();
        assert!(
            format!("{:?}", open.err()).contains("HangsInCreation"),
            "iceoryx2 refuses a locked service"
        );
        // (The open waited out the creation timeout; the file is made young again.)
        File::open(&made[0])
            .unwrap()
            .set_modified(SystemTime::now())
            .unwrap();
        assert_eq!(
            remove_services_hung_in_creation(&prefix),
            0,
            "locked for less than the creation timeout: perhaps still being made"
        );
        File::open(&made[0])
            .unwrap()
            .set_modified(SystemTime::now() - Duration::from_secs(5))
            .unwrap();
        assert_eq!(remove_services_hung_in_creation(&prefix), 1);
        let service = node
            .service_builder(&name)
            .event()
            .open_or_create()
            .expect("made again");
        drop(service);
        drop(node);
        remove_leftovers_if_unused(&prefix);
        let left = files_of(&prefix, &[SHM_DIR.into(), "/tmp/iceoryx2".into()]);
        assert_eq!(left, Vec::<PathBuf>::new());
    }

    /// The files named `prefix*` under `dirs`, at any depth.
    fn files_of(prefix: &str, dirs: &[PathBuf]) -> Vec<PathBuf> {
        dirs.iter()
            .flat_map(|d| walk(d))
            .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(prefix))
            .collect()
    }

    fn walk(dir: &Path) -> Vec<PathBuf> {
        let mut found = Vec::new();
        for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            if entry.file_type().is_ok_and(|t| t.is_dir()) {
                found.extend(walk(&entry.path()));
            } else {
                found.push(entry.path());
            }
        }
        found
    }
}
