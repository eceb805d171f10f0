//! The camera id: part of every service name and of every frame header.

use core::fmt;
use iceoryx2::prelude::ZeroCopySend;

const CAPACITY: usize = 16;

/// A camera's id, e.g. `main`: 1 to 16 characters of `a-z`, `0-9`, `_` and `-`, so that it
/// is a valid service-name segment. Fixed-size so that it fits in a `#[repr(C)]` header.
#[repr(C)]
#[derive(Default, Clone, Copy, PartialEq, Eq, Hash, ZeroCopySend)]
#[type_name("pitchcam::CameraId/v1")]
pub struct CameraId {
    bytes: [u8; CAPACITY],
}

/// Why a string is not a camera id.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CameraIdError {
    #[error("camera id is empty")]
    Empty,
    #[error("camera id {id:?} is longer than {CAPACITY} characters")]
    TooLong { id: String },
    #[error("camera id {id:?} may only hold a-z, 0-9, '_' and '-'")]
    InvalidCharacter { id: String },
}

impl CameraId {
    pub fn new(id: &str) -> Result<Self, CameraIdError> {
        if id.is_empty() {
            return Err(CameraIdError::Empty);
        }
        if id.len() > CAPACITY {
            return Err(CameraIdError::TooLong { id: id.to_owned() });
        }
        if !id
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
        {
            return Err(CameraIdError::InvalidCharacter { id: id.to_owned() });
        }
        let mut bytes = [0; CAPACITY];
        bytes[..id.len()].copy_from_slice(id.as_bytes());
        Ok(Self { bytes })
    }

    pub fn as_str(&self) -> &str {
        let len = self.bytes.iter().position(|&b| b == 0).unwrap_or(CAPACITY);
        // Only `new` writes the bytes, and it admits ASCII alone.
        core::str::from_utf8(&self.bytes[..len]).unwrap_or("")
    }
}

impl fmt::Display for CameraId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Debug for CameraId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CameraId({:?})", self.as_str())
    }
}

impl core::str::FromStr for CameraId {
    type Err = CameraIdError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_id_round_trips_through_its_bytes() {
        let id = CameraId::new("main").unwrap();
        assert_eq!(id.as_str(), "main");
        assert_eq!(
            CameraId::new("abcdefghijklmnop").unwrap().as_str(),
            "abcdefghijklmnop"
        );
    }

    #[test]
    fn camera_id_refuses_what_is_not_a_service_name_segment() {
        assert_eq!(CameraId::new(""), Err(CameraIdError::Empty));
        assert!(matches!(
            CameraId::new("abcdefghijklmnopq"),
            Err(CameraIdError::TooLong { .. })
        ));
        assert!(matches!(
            CameraId::new("a/b"),
            Err(CameraIdError::InvalidCharacter { .. })
        ));
        assert!(matches!(
            CameraId::new("Main"),
            Err(CameraIdError::InvalidCharacter { .. })
        ));
    }
}
