//! Which pictures a run made. Every verb that draws a PNG lists it with its size and hash: in
//! its own JSON (`verification.json`, `adjustment.json`) or, for `georef --precision-map`,
//! which has no JSON, in `pictures.json` beside the picture with the point cloud it was drawn
//! from. The report shows only listed pictures whose bytes still match, so a stale picture of
//! an earlier run is never shown as this run's.

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::io::atomic::write_atomic;
use crate::{Error, Result};

/// The manifest of pictures that have no JSON of their own to be listed in.
pub const MANIFEST: &str = "pictures.json";

/// Largest manifest read (it holds a few lines per picture).
const MAX_MANIFEST_BYTES: u64 = 16 << 20;

/// FNV-1a, 64 bit: enough to tell a picture from another one (not a guard against forgery).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The list entry of the picture just written at `path`: its file name, size and hash, and
/// `group` (what it shows: "before", "after", "before_after" or "precision").
pub fn entry(path: &Path, group: &str) -> Result<Value> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    Ok(json!({
        "file": path.file_name().unwrap_or_default().to_string_lossy(),
        "group": group,
        "bytes": bytes.len(),
        "fnv1a64": format!("{:016x}", fnv1a64(&bytes)),
    }))
}

/// A listed picture as found now.
#[derive(Debug)]
pub enum Found {
    /// Its bytes are the listed ones.
    Current(Vec<u8>),
    Missing,
    /// Another size or hash than listed: drawn again by another run, or replaced.
    Changed,
}

/// Looks up the picture `entry` lists in `dir`.
pub fn find(dir: &Path, entry: &Value) -> (String, Found) {
    let name = entry["file"].as_str().unwrap_or_default().to_string();
    // Only a plain name in the folder: a list never points elsewhere.
    if name.is_empty() || Path::new(&name).file_name() != Some(name.as_ref()) {
        return (name, Found::Missing);
    }
    let path = dir.join(&name);
    let Ok(meta) = std::fs::metadata(&path) else {
        return (name, Found::Missing);
    };
    if !meta.is_file() || Some(meta.len()) != entry["bytes"].as_u64() {
        return (name, Found::Changed);
    }
    match std::fs::read(&path) {
        Ok(b) if entry["fnv1a64"].as_str() == Some(&format!("{:016x}", fnv1a64(&b))) => {
            (name, Found::Current(b))
        }
        Ok(_) => (name, Found::Changed),
        Err(_) => (name, Found::Missing),
    }
}

/// Size and modification time (ns since the epoch) of a file: what a picture drawn from it
/// records, so that a rewritten source shows the picture as stale.
pub fn stamp(path: &Path) -> Option<(u64, u128)> {
    let m = std::fs::metadata(path).ok()?;
    let t = m
        .modified()
        .ok()?
        .duration_since(std::time::UNIX_EPOCH)
        .ok()?;
    Some((m.len(), t.as_nanos()))
}

/// Lists `picture` (just drawn from the point cloud `source`) in the [`MANIFEST`] of its
/// folder, replacing an earlier entry of the same name. Runs into one folder at once are
/// serialised by a lock on the folder.
pub fn register(picture: &Path, source: &Path) -> Result<()> {
    let dir = match picture.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut e = entry(picture, "precision")?;
    let (bytes, modified) =
        stamp(source).ok_or_else(|| Error::file(source, "written, but cannot be read back"))?;
    let canon = |p: &Path| std::fs::canonicalize(p).ok();
    let from = match (canon(&dir), source.parent().and_then(&canon)) {
        (Some(a), Some(b)) if a == b => {
            PathBuf::from(source.file_name().unwrap_or_default().to_os_string())
        }
        _ => canon(source).unwrap_or_else(|| source.to_path_buf()),
    };
    e["made_by"] = json!("georef --precision-map");
    e["from"] = json!(from.display().to_string());
    e["from_bytes"] = json!(bytes);
    e["from_modified_ns"] = json!(modified.to_string());
    let _lock = DirLock::new(&dir);
    let path = dir.join(MANIFEST);
    let mut list: Vec<Value> = match read_manifest(&path) {
        Ok(None) => Vec::new(),
        Ok(Some(v)) if v["pictures"].is_array() => {
            v["pictures"].as_array().cloned().unwrap_or_default()
        }
        // Someone else's file of that name is never replaced: the map is then only unlisted.
        _ => return Ok(()),
    };
    list.retain(|p| p["file"] != e["file"]);
    list.push(e);
    let doc = json!({
        "about": "rigor: pictures drawn into this folder by verbs without a JSON of their own, with the file each was drawn from (size, modification time) and its own size and FNV-1a hash; `rigor report` shows only those that still match",
        "pictures": list,
    });
    let text = serde_json::to_string_pretty(&doc).map_err(|e| Error::Internal(e.to_string()))?;
    write_atomic(&path, text.as_bytes())
}

/// The manifest at `path`, `None` when there is none.
pub fn read_manifest(path: &Path) -> Result<Option<Value>> {
    let Ok(meta) = std::fs::metadata(path) else {
        return Ok(None);
    };
    if meta.len() > MAX_MANIFEST_BYTES {
        return Err(Error::file(
            path,
            format!(
                "{} bytes: larger than any picture list ({MAX_MANIFEST_BYTES})",
                meta.len()
            ),
        ));
    }
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| Error::file(path, e.to_string()))
}

/// Whether a manifest entry's source is the file `source` as it is now.
pub fn source_unchanged(entry: &Value, source: &Path) -> bool {
    stamp(source).is_some_and(|(b, t)| {
        entry["from_bytes"].as_u64() == Some(b)
            && entry["from_modified_ns"].as_str() == Some(&t.to_string())
    })
}

/// An exclusive lock on a folder, released on drop (none where the platform has no flock).
struct DirLock(#[allow(dead_code)] Option<std::fs::File>);

impl DirLock {
    fn new(dir: &Path) -> DirLock {
        let file = std::fs::File::open(dir).ok();
        #[cfg(unix)]
        if let Some(f) = &file {
            use std::os::unix::io::AsRawFd;
            // SAFETY: flock on a descriptor this struct owns; the lock goes with the file.
            unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) };
        }
        DirLock(file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv_matches_the_published_vectors() {
        // FNV-1a 64 test vectors (Fowler, Noll, Vo: "a" and "foobar").
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn a_changed_or_missing_picture_is_told_apart() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.png");
        std::fs::write(&p, b"first").unwrap();
        let e = entry(&p, "before").unwrap();
        assert!(matches!(find(d.path(), &e).1, Found::Current(b) if b == b"first"));
        std::fs::write(&p, b"other").unwrap();
        assert!(matches!(find(d.path(), &e).1, Found::Changed));
        std::fs::remove_file(&p).unwrap();
        assert!(matches!(find(d.path(), &e).1, Found::Missing));
        let outside = json!({"file": "../a.png", "bytes": 5, "fnv1a64": "0"});
        assert!(matches!(find(d.path(), &outside).1, Found::Missing));
    }

    #[test]
    fn register_replaces_and_tracks_the_source() {
        let d = tempfile::tempdir().unwrap();
        let (png, laz) = (d.path().join("L01_precision.png"), d.path().join("L01.laz"));
        std::fs::write(&laz, b"points").unwrap();
        std::fs::write(&png, b"map 1").unwrap();
        register(&png, &laz).unwrap();
        std::fs::write(&png, b"map 2").unwrap();
        register(&png, &laz).unwrap();
        let m = read_manifest(&d.path().join(MANIFEST)).unwrap().unwrap();
        let list = m["pictures"].as_array().unwrap();
        assert_eq!(list.len(), 1);
        assert_eq!(list[0]["from"], "L01.laz");
        assert!(matches!(find(d.path(), &list[0]).1, Found::Current(b) if b == b"map 2"));
        assert!(source_unchanged(&list[0], &laz));
        std::fs::write(&laz, b"other points").unwrap();
        assert!(!source_unchanged(&list[0], &laz));
        // A file of that name that is not a picture list stays as it was.
        let other = tempfile::tempdir().unwrap();
        let (png, laz) = (other.path().join("m.png"), other.path().join("m.laz"));
        std::fs::write(&laz, b"points").unwrap();
        std::fs::write(&png, b"map").unwrap();
        std::fs::write(other.path().join(MANIFEST), b"{\"mine\": 1}").unwrap();
        register(&png, &laz).unwrap();
        assert_eq!(
            std::fs::read(other.path().join(MANIFEST)).unwrap(),
            b"{\"mine\": 1}"
        );
    }
}
