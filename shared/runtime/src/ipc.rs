//! iceoryx2 node setup. Every process builds its iceoryx2 configuration here, so that one
//! environment variable, `PITCHCAM_IPC_PREFIX`, isolates a whole pipeline's shared memory
//! (tests run pipelines in parallel that never see each other).

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, NodeCreationFailure};
use iceoryx2::prelude::{FileName, NodeName, SemanticString, ipc};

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

/// Creates a node under an explicit prefix (benchmarks and tests that isolate themselves).
pub fn node_with_prefix(name: &str, prefix: &str) -> Result<Node<ipc::Service>, NodeSetupError> {
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|_| NodeSetupError::InvalidPrefix {
            prefix: prefix.to_owned(),
        })?;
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
