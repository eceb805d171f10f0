//! iceoryx2 node setup. Every process builds its iceoryx2 configuration here, so that one
//! environment variable, `PITCHCAM_IPC_PREFIX`, isolates a whole pipeline's shared memory
//! (tests run pipelines in parallel that never see each other).

use std::fs::File;
use std::io::{Read, Write};
use std::path::PathBuf;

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
    /// The supervisor's node.
    pub node: Node<ipc::Service>,
    /// Nodes of dead processes (a killed pipeline) whose resources were removed.
    pub dead_nodes_cleaned: u64,
    lock: Option<(PathBuf, Flock<File>)>,
    prefix: String,
}

impl Claim {
    /// Removes what processes that died left in shared memory: their nodes, and their ports
    /// and tags in the services they used. Called when a worker dies, while the services it
    /// used are still open (a tag of a service that is gone can no longer be cleaned);
    /// returns the nodes removed and those that could not be.
    pub fn clean_dead_nodes(&self) -> (u64, u64) {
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
        remove_counter_files_if_last(&self.prefix, &self.node);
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
    let name = format!("pitchcam-run:{camera}");
    let node = node_with_prefix(&name, &prefix)?;
    let cleaned = node.try_cleanup_dead_nodes();
    tighten_counter_files(&prefix);
    Ok(Claim {
        node,
        dead_nodes_cleaned: cleaned.cleanups,
        lock: Some((path, lock)),
        prefix,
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

/// Removes iceoryx2's node counter of `prefix` when no node but `own` lives under it any
/// more: nothing of a prefix outlives its last pipeline. (Its next node creates it anew.)
pub fn remove_counter_files_if_last(prefix: &str, own: &Node<ipc::Service>) {
    let Ok(config) = config_for(prefix) else {
        return;
    };
    use iceoryx2::node::NodeView as _;
    let own_id = *own.id();
    let mut others = 0;
    let listed = Node::<ipc::Service>::list(&config, |state| {
        if let iceoryx2::node::NodeState::Alive(view) = state
            && *view.id() != own_id
        {
            others += 1;
        }
        iceoryx2::prelude::CallbackProgression::Continue
    });
    if listed.is_err() || others > 0 {
        return;
    }
    for path in counter_files(prefix) {
        let _ = std::fs::remove_file(&path);
    }
}
