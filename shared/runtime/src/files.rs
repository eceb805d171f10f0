//! Files written whole or not at all, and the versioned JSON files the learnt models are kept
//! in (their first keys `"format"` and `"version"`).

use std::io::Write as _;
use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

/// Writes `bytes` to `path` atomically: to a temporary file beside it, synced, then renamed
/// over `path`, so that a reader sees the old file or the new one, never half of one. A
/// folder of `path` that does not exist yet is made (a model learnt for minutes is not lost
/// to a `models/` not made beforehand).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir)?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// Writes `value` to `path` as one line of JSON, atomically ([`write_atomically`]).
pub fn save_json<T: Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let mut json = serde_json::to_vec(value).map_err(std::io::Error::other)?;
    json.push(b'\n');
    write_atomically(path, &json)
}

/// Why a versioned JSON file was refused.
#[derive(Debug)]
pub enum Refused {
    /// It could not be read.
    Read(std::io::Error),
    /// Not a file of the format asked for: what was found instead.
    OtherFormat(String),
    /// The format asked for, of another version.
    Version(u32),
    /// The format asked for, but cut short or broken.
    Corrupt(String),
}

/// Reads `path`, a JSON file of `format` at `version`, into `T` ([`parse_versioned`]).
pub fn load_versioned<T: DeserializeOwned>(
    path: &Path,
    format: &str,
    version: u32,
) -> Result<T, Refused> {
    let bytes = std::fs::read(path).map_err(Refused::Read)?;
    parse_versioned(&bytes, format, version)
}

/// Parses `bytes` as a JSON file of `format` at `version`. Its header is read first, so that
/// a file of another format or version is told as such, not as a parse error; a file that
/// starts as this format but does not parse (cut short, say) is corrupt.
pub fn parse_versioned<T: DeserializeOwned>(
    bytes: &[u8],
    format: &str,
    version: u32,
) -> Result<T, Refused> {
    #[derive(serde::Deserialize)]
    struct Header {
        format: Option<String>,
        version: Option<u32>,
    }
    let looks_like = bytes
        .trim_ascii_start()
        .starts_with(format!("{{\"format\":\"{format}\"").as_bytes());
    let header: Header = match serde_json::from_slice(bytes) {
        Ok(h) => h,
        Err(e) if looks_like || e.is_eof() => return Err(Refused::Corrupt(e.to_string())),
        Err(e) => return Err(Refused::OtherFormat(e.to_string())),
    };
    if header.format.as_deref() != Some(format) {
        return Err(Refused::OtherFormat(format!(
            "its \"format\" is {:?}, not {format:?}",
            header.format
        )));
    }
    match header.version {
        Some(v) if v == version => {}
        Some(found) => return Err(Refused::Version(found)),
        None => return Err(Refused::Corrupt("no \"version\"".into())),
    }
    serde_json::from_slice(bytes).map_err(|e| Refused::Corrupt(e.to_string()))
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_missing_folder_is_made_and_a_file_in_the_way_is_an_error() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let path = dir.path().join("models/new/f");
        super::write_atomically(&path, b"x").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(std::fs::read(&path).ok().as_deref(), Some(&b"x"[..]));
        let blocked = dir.path().join("models/new/f/g");
        assert!(super::write_atomically(&blocked, b"y").is_err());
    }

    #[test]
    fn a_file_is_replaced_whole_and_nothing_else_is_left() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let path = dir.path().join("f");
        for text in ["first", "second"] {
            super::write_atomically(&path, text.as_bytes()).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(std::fs::read_to_string(&path).ok().as_deref(), Some(text));
        }
        assert_eq!(
            std::fs::read_dir(dir.path()).map(Iterator::count).ok(),
            Some(1)
        );
    }

    #[test]
    fn a_versioned_file_is_refused_for_what_it_is() {
        use super::{Refused, parse_versioned};
        #[derive(serde::Serialize, serde::Deserialize, Debug, PartialEq)]
        struct F {
            format: String,
            version: u32,
            x: u32,
        }
        let good = br#"{"format":"f","version":2,"x":5}"#;
        let f: F = parse_versioned(good, "f", 2).unwrap_or_else(|e| panic!("{e:?}"));
        assert_eq!(f.x, 5);
        let refused = |bytes: &[u8]| parse_versioned::<F>(bytes, "f", 2).err();
        assert!(matches!(refused(&good[..20]), Some(Refused::Corrupt(_))));
        assert!(matches!(
            refused(br#"{"format":"f","version":3,"x":5}"#),
            Some(Refused::Version(3))
        ));
        assert!(matches!(
            refused(br#"{"format":"g","version":2}"#),
            Some(Refused::OtherFormat(_))
        ));
        assert!(matches!(refused(b"\x89PNG"), Some(Refused::OtherFormat(_))));
        assert!(matches!(
            refused(br#"{"format":"f","x":5}"#),
            Some(Refused::Corrupt(_))
        ));
        assert!(matches!(
            refused(br#"{"format":"f","version":2,"x":"five"}"#),
            Some(Refused::Corrupt(_))
        ));
    }
}
