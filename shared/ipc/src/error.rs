//! One error type for every port. Each variant that concerns a topic names it (the full service
//! name, `huge/<run>/<topic>`), so a log line says which conversation went wrong.

use std::time::Duration;

/// What can go wrong between two roles.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("invalid run id {0:?}: use 1 to 32 characters of A-Z, a-z, 0-9 and '-'")]
    InvalidRunId(String),

    #[error("invalid role name {0:?}: use 1 to 32 characters of A-Z, a-z, 0-9, '-' and '_'")]
    InvalidRoleName(String),

    /// The service exists but was created by a peer that speaks another protocol version or lays
    /// its messages out differently (iceoryx2 compares type names, sizes and alignments).
    #[error("{topic}: the peer that created this service is incompatible ({detail}); this process speaks protocol version {expected}")]
    IncompatiblePeer {
        topic: String,
        detail: String,
        expected: u32,
    },

    /// A message carried another protocol version than ours.
    #[error("{topic}: refused a message of protocol version {found}; this process speaks protocol version {expected}")]
    ProtocolMismatch {
        topic: String,
        found: u32,
        expected: u32,
    },

    /// A message whose header does not agree with its payload (or carries an unknown enum value).
    #[error("{topic}: refused a malformed message: {reason}")]
    Malformed { topic: String, reason: String },

    /// A message this port will not send (too large for a fixed-size message, inconsistent dims).
    #[error("{topic}: cannot send this message: {reason}")]
    Unsendable { topic: String, reason: String },

    /// A blocking send gave up: some consumer kept its queue full for `waited`. The consumers that
    /// had room got the message; the stuck one did not.
    #[error("{topic}: a consumer's queue stayed full for {waited:?}; the message was not delivered to it")]
    DeliveryTimedOut { topic: String, waited: Duration },

    /// A refusing send found a consumer's queue full; the caller keeps the message.
    #[error("{topic}: a consumer's queue is full; the message was refused")]
    ConsumerFull { topic: String },

    /// Any other failure of iceoryx2 (resources, permissions, a corrupted service).
    #[error("{topic}: {action} failed: {reason}")]
    Transport {
        topic: String,
        action: &'static str,
        reason: String,
    },
}

impl IpcError {
    pub(crate) fn transport(
        topic: &str,
        action: &'static str,
        reason: impl std::fmt::Debug,
    ) -> Self {
        IpcError::Transport {
            topic: topic.to_string(),
            action,
            reason: format!("{reason:?}"),
        }
    }

    pub(crate) fn malformed(topic: &str, reason: impl Into<String>) -> Self {
        IpcError::Malformed {
            topic: topic.to_string(),
            reason: reason.into(),
        }
    }

    pub(crate) fn unsendable(topic: &str, reason: impl Into<String>) -> Self {
        IpcError::Unsendable {
            topic: topic.to_string(),
            reason: reason.into(),
        }
    }
}
