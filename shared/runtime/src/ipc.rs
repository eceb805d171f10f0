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
}

impl Drop for Claim {
    fn drop(&mut self) {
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
    Ok(Claim {
        node,
        dead_nodes_cleaned: cleaned.cleanups,
        lock: Some((path, lock)),
    })
}

/// Creates a node under an explicit prefix (benchmarks and tests that isolate themselves).
pub fn node_with_prefix(name: &str, prefix: &str) -> Result<Node<ipc::Service>, NodeSetupError> {
    let config = config_for(prefix)?;
    let node_name = NodeName::new(name).map_err(|_| NodeSetupError::InvalidNodeName {
        name: name.to_owned(),
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .create::<ipc::Service>()
        .map_err(|source| NodeSetupError::Create {
            name: name.to_owned(),
            source,
        })
}
