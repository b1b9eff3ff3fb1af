//! Where a capture's files come from: a folder, or a .zip / .tar.gz read into memory with safety checks.
//! Archive entries that escape the bundle or are links are refused; bytes and entries are capped.

use std::borrow::Cow;
use std::cell::Cell;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Component, Path, PathBuf};
use std::rc::Rc;
use std::sync::atomic::{AtomicU64, Ordering};

use super::{CaptureError, Limits};

/// Files that mark the root of a capture: a bundle or REC-MV's layout.
const ROOT_MARKERS: [&str; 2] = ["capture.json", "smpl_rec.npz"];

/// The files of one capture, addressed by '/'-separated paths relative to its root.
pub(crate) struct Source {
    kind: Kind,
    budget: Budget,
}

enum Kind {
    Dir(PathBuf),
    Memory(BTreeMap<String, Vec<u8>>),
}

/// Why one file could not be read. TooLarge is fatal for the whole load; the others become problems.
pub(crate) enum ReadError {
    Missing,
    Unreadable(String),
    TooLarge(CaptureError),
}

/// Uncompressed bytes read so far against `max_total_bytes`, shared by the parallel frame readers.
struct Budget {
    used: AtomicU64,
    limit: u64,
}

impl Budget {
    fn new(limit: u64) -> Self {
        Budget {
            used: AtomicU64::new(0),
            limit,
        }
    }

    fn remaining(&self) -> u64 {
        self.limit.saturating_sub(self.used.load(Ordering::Relaxed))
    }

    fn charge(&self, bytes: u64, entry: &str) -> Result<(), CaptureError> {
        let before = self.used.fetch_add(bytes, Ordering::Relaxed);
        if before.saturating_add(bytes) > self.limit {
            return Err(too_large(self.limit, entry));
        }
        Ok(())
    }
}

fn too_large(limit: u64, entry: &str) -> CaptureError {
    CaptureError::TooLarge {
        what: format!("uncompressed size (reached at {entry})"),
        limit,
    }
}

impl Source {
    /// Opens a folder, .zip or .tar.gz (told apart by content, not by name) and finds the capture's root.
    pub(crate) fn open(path: &Path, limits: &Limits) -> Result<Source, CaptureError> {
        let shown = path.display().to_string();
        let meta = std::fs::metadata(path).map_err(|source| CaptureError::Io {
            path: shown.clone(),
            source,
        })?;
        let budget = Budget::new(limits.max_total_bytes);
        if meta.is_dir() {
            let root = dir_root(path).map_err(|source| CaptureError::Io {
                path: shown.clone(),
                source,
            })?;
            return Ok(Source {
                kind: Kind::Dir(root),
                budget,
            });
        }
        let mut magic = [0u8; 4];
        let n = File::open(path)
            .and_then(|mut f| read_up_to(&mut f, &mut magic))
            .map_err(|source| CaptureError::Io {
                path: shown.clone(),
                source,
            })?;
        let files = match &magic[..n] {
            [b'P', b'K', 3, 4] | [b'P', b'K', 5, 6] => read_zip(path, limits, &budget)?,
            [0x1f, 0x8b, ..] => read_tar_gz(path, limits, &budget)?,
            _ => {
                return Err(CaptureError::UnreadableArchive {
                    path: shown,
                    reason: "not a folder, .zip or .tar.gz (checked by content)".into(),
                });
            }
        };
        Ok(Source {
            kind: Kind::Memory(strip_single_top_folder(files)),
            budget,
        })
    }

    pub(crate) fn exists(&self, rel: &str) -> bool {
        match &self.kind {
            Kind::Dir(root) => root.join(rel).is_file(),
            Kind::Memory(files) => files.contains_key(rel),
        }
    }

    /// Names of the files directly inside folder `dir` ("" for the root), sorted.
    pub(crate) fn list(&self, dir: &str) -> Vec<String> {
        match &self.kind {
            Kind::Dir(root) => {
                let Ok(read) = std::fs::read_dir(root.join(dir)) else {
                    return Vec::new();
                };
                let mut names: Vec<String> = read
                    .filter_map(Result::ok)
                    .filter(|e| e.file_type().is_ok_and(|t| t.is_file() || t.is_symlink()))
                    .filter_map(|e| e.file_name().into_string().ok())
                    .collect();
                names.sort();
                names
            }
            Kind::Memory(files) => {
                let prefix = if dir.is_empty() {
                    String::new()
                } else {
                    format!("{}/", dir.trim_end_matches('/'))
                };
                files
                    .keys()
                    .filter_map(|k| k.strip_prefix(&prefix))
                    .filter(|rest| !rest.is_empty() && !rest.contains('/'))
                    .map(str::to_string)
                    .collect()
            }
        }
    }

    /// The bytes of one file. `rel` must already have passed `check_relative_path`.
    pub(crate) fn read(&self, rel: &str) -> Result<Cow<'_, [u8]>, ReadError> {
        match &self.kind {
            Kind::Memory(files) => files
                .get(rel)
                .map(|v| Cow::Borrowed(v.as_slice()))
                .ok_or(ReadError::Missing),
            Kind::Dir(root) => {
                let path = root.join(rel);
                // A symlink inside a folder upload may point anywhere on the server; only files that
                // resolve inside the capture's folder are read.
                let real = match path.canonicalize() {
                    Ok(p) => p,
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(ReadError::Missing),
                    Err(e) => return Err(ReadError::Unreadable(e.to_string())),
                };
                if !real.starts_with(root) {
                    return Err(ReadError::Unreadable(
                        "resolves outside the capture folder".into(),
                    ));
                }
                let file = File::open(&real).map_err(|e| ReadError::Unreadable(e.to_string()))?;
                let remaining = self.budget.remaining();
                let mut bytes = Vec::new();
                file.take(remaining.saturating_add(1))
                    .read_to_end(&mut bytes)
                    .map_err(|e| ReadError::Unreadable(e.to_string()))?;
                self.budget
                    .charge(bytes.len() as u64, rel)
                    .map_err(ReadError::TooLarge)?;
                Ok(Cow::Owned(bytes))
            }
        }
    }
}

fn read_up_to(f: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match f.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

/// The folder's canonical path, or that of its single subfolder when the capture sits one level down
/// (as when someone unpacks `capture.zip` into `capture/capture/`).
fn dir_root(path: &Path) -> std::io::Result<PathBuf> {
    let root = path.canonicalize()?;
    if ROOT_MARKERS.iter().any(|m| root.join(m).is_file()) {
        return Ok(root);
    }
    let mut subdirs = Vec::new();
    let mut other_files = false;
    for entry in std::fs::read_dir(&root)? {
        let entry = entry?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if is_os_clutter(&name) {
            continue;
        }
        if entry.file_type()?.is_dir() {
            subdirs.push(entry.path());
        } else {
            other_files = true;
        }
    }
    if let [only] = subdirs.as_slice()
        && !other_files
    {
        return only.canonicalize();
    }
    Ok(root)
}

/// Files that archivers and file managers add next to what people meant to upload.
fn is_os_clutter(name: &str) -> bool {
    name == "__MACOSX" || name == ".DS_Store" || name.starts_with("._")
}

/// Checks an archive entry's name and returns it as a clean '/'-separated relative path (no `.` parts).
fn clean_entry_name(name: &str) -> Result<String, CaptureError> {
    let unsafe_entry = |reason: &str| CaptureError::UnsafeEntry {
        entry: name.to_string(),
        reason: reason.to_string(),
    };
    if name.contains('\0') {
        return Err(unsafe_entry("name contains a NUL byte"));
    }
    // Backslashes are separators to Windows extractors, so they count as such here.
    let normalized = name.replace('\\', "/");
    if normalized.starts_with('/') {
        return Err(unsafe_entry("absolute path"));
    }
    let bytes = normalized.as_bytes();
    if bytes.len() >= 2 && bytes[1] == b':' && bytes[0].is_ascii_alphabetic() {
        return Err(unsafe_entry("absolute path (drive letter)"));
    }
    let mut parts = Vec::new();
    for part in normalized.split('/') {
        match part {
            "" | "." => {}
            ".." => return Err(unsafe_entry("path contains `..`")),
            p => parts.push(p),
        }
    }
    Ok(parts.join("/"))
}

/// Checks a path named inside capture.json: relative, '/'-separated, without `..`.
pub(crate) fn check_relative_path(path: &str) -> Result<(), String> {
    if path.is_empty() {
        return Err("empty path".into());
    }
    let p = Path::new(path);
    let bad = path.contains('\\')
        || path.contains('\0')
        || p.components()
            .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir));
    if bad {
        return Err(format!(
            "{path:?} must be a relative path inside the bundle ('/'-separated, no `..`)"
        ));
    }
    Ok(())
}

/// Normalizes a checked capture.json path to the form archive keys have (no `./` parts).
pub(crate) fn normalize(path: &str) -> String {
    path.split('/')
        .filter(|p| !p.is_empty() && *p != ".")
        .collect::<Vec<_>>()
        .join("/")
}

fn insert_entry(
    files: &mut BTreeMap<String, Vec<u8>>,
    name: String,
    bytes: Vec<u8>,
) -> Result<(), CaptureError> {
    if files.contains_key(&name) {
        // Readers disagree on which duplicate wins, which is how archives show different content to a
        // scanner and to the extractor.
        return Err(CaptureError::UnsafeEntry {
            entry: name,
            reason: "appears twice in the archive".into(),
        });
    }
    files.insert(name, bytes);
    Ok(())
}

/// Reads up to `remaining` bytes, counting what actually comes out of the decompressor.
fn read_capped(
    reader: &mut impl Read,
    remaining: u64,
    hint: u64,
    limit: u64,
    entry: &str,
) -> Result<Vec<u8>, ReadFail> {
    let mut bytes = Vec::with_capacity(hint.min(remaining).min(64 << 20) as usize);
    reader
        .take(remaining.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(ReadFail::Io)?;
    if bytes.len() as u64 > remaining {
        return Err(ReadFail::Fatal(too_large(limit, entry)));
    }
    Ok(bytes)
}

enum ReadFail {
    Io(std::io::Error),
    Fatal(CaptureError),
}

fn read_zip(
    path: &Path,
    limits: &Limits,
    budget: &Budget,
) -> Result<BTreeMap<String, Vec<u8>>, CaptureError> {
    let shown = path.display().to_string();
    let unreadable = |reason: String| CaptureError::UnreadableArchive {
        path: shown.clone(),
        reason,
    };
    let file = File::open(path).map_err(|source| CaptureError::Io {
        path: shown.clone(),
        source,
    })?;
    let mut zip = zip::ZipArchive::new(BufReader::new(file)).map_err(|e| unreadable(e.to_string()))?;
    if zip.len() > limits.max_entries {
        return Err(CaptureError::TooManyEntries {
            limit: limits.max_entries,
        });
    }
    let mut files = BTreeMap::new();
    for i in 0..zip.len() {
        let mut entry = zip
            .by_index(i)
            .map_err(|e| unreadable(format!("entry {i}: {e}")))?;
        let name = entry
            .name()
            .map_err(|e| unreadable(format!("entry {i}: {e}")))?
            .to_string();
        if entry.is_symlink() {
            return Err(CaptureError::UnsafeEntry {
                entry: name,
                reason: "symbolic link".into(),
            });
        }
        let clean = clean_entry_name(&name)?;
        if entry.is_dir() || clean.is_empty() || clean.split('/').any(is_os_clutter) {
            continue;
        }
        let remaining = budget.remaining();
        // The header's size is only a hint for an early refusal; the bytes are counted as they come.
        let declared = entry.size();
        if declared > remaining {
            return Err(too_large(budget.limit, &name));
        }
        let bytes =
            read_capped(&mut entry, remaining, declared, budget.limit, &name).map_err(|f| match f {
                ReadFail::Io(e) => unreadable(format!("{name}: {e}")),
                ReadFail::Fatal(e) => e,
            })?;
        budget.charge(bytes.len() as u64, &name)?;
        insert_entry(&mut files, clean, bytes)?;
    }
    Ok(files)
}

/// Counts every decompressed byte of a tar stream, so data the tar reader skips (or reads for its own
/// long-name headers) is capped too.
struct CountingReader<R> {
    inner: R,
    remaining: u64,
    exceeded: Rc<Cell<bool>>,
}

impl<R: Read> Read for CountingReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.remaining == 0 {
            self.exceeded.set(true);
            return Err(std::io::Error::other(
                "decompressed stream exceeds the size limit",
            ));
        }
        let want = buf.len().min(self.remaining.min(usize::MAX as u64) as usize);
        let n = self.inner.read(&mut buf[..want])?;
        self.remaining -= n as u64;
        Ok(n)
    }
}

fn read_tar_gz(
    path: &Path,
    limits: &Limits,
    budget: &Budget,
) -> Result<BTreeMap<String, Vec<u8>>, CaptureError> {
    let shown = path.display().to_string();
    let file = File::open(path).map_err(|source| CaptureError::Io {
        path: shown.clone(),
        source,
    })?;
    let exceeded = Rc::new(Cell::new(false));
    // Headers and padding take up to 1 KiB per entry on top of the file bytes.
    let stream_cap = budget
        .limit
        .saturating_add((limits.max_entries as u64).saturating_add(2).saturating_mul(1024));
    let counting = CountingReader {
        inner: flate2::read::MultiGzDecoder::new(BufReader::new(file)),
        remaining: stream_cap,
        exceeded: exceeded.clone(),
    };
    let fail = |e: std::io::Error| {
        if exceeded.get() {
            too_large(budget.limit, "the decompressed tar stream")
        } else {
            CaptureError::UnreadableArchive {
                path: shown.clone(),
                reason: e.to_string(),
            }
        }
    };
    let mut archive = tar::Archive::new(counting);
    let mut files = BTreeMap::new();
    let mut count = 0usize;
    for entry in archive.entries().map_err(fail)? {
        let mut entry = entry.map_err(fail)?;
        count += 1;
        if count > limits.max_entries {
            return Err(CaptureError::TooManyEntries {
                limit: limits.max_entries,
            });
        }
        let name = String::from_utf8_lossy(&entry.path_bytes()).into_owned();
        let kind = entry.header().entry_type();
        use tar::EntryType as E;
        match kind {
            E::Symlink => {
                return Err(CaptureError::UnsafeEntry {
                    entry: name,
                    reason: "symbolic link".into(),
                });
            }
            E::Link => {
                return Err(CaptureError::UnsafeEntry {
                    entry: name,
                    reason: "hard link".into(),
                });
            }
            E::Directory => {
                clean_entry_name(&name)?;
                continue;
            }
            // git archive writes a pax global header (the commit id): metadata, not a file.
            E::XGlobalHeader => continue,
            // Sparse files expand to more than they store; read_capped below counts the expanded bytes.
            E::Regular | E::Continuous | E::GNUSparse => {}
            other => {
                return Err(CaptureError::UnsafeEntry {
                    entry: name,
                    reason: format!("special file (tar type {:?})", other.as_byte() as char),
                });
            }
        }
        let clean = clean_entry_name(&name)?;
        if clean.is_empty() || clean.split('/').any(is_os_clutter) {
            continue;
        }
        let remaining = budget.remaining();
        let declared = entry.header().size().unwrap_or(0);
        if declared > remaining {
            return Err(too_large(budget.limit, &name));
        }
        let bytes =
            read_capped(&mut entry, remaining, declared, budget.limit, &name).map_err(|f| match f {
                ReadFail::Io(e) => fail(e),
                ReadFail::Fatal(e) => e,
            })?;
        budget.charge(bytes.len() as u64, &name)?;
        insert_entry(&mut files, clean, bytes)?;
    }
    Ok(files)
}

/// People zip a folder as often as its contents: with no marker file at the root and one folder holding
/// everything, that folder is the root.
fn strip_single_top_folder(files: BTreeMap<String, Vec<u8>>) -> BTreeMap<String, Vec<u8>> {
    if ROOT_MARKERS.iter().any(|m| files.contains_key(*m)) {
        return files;
    }
    let mut top: Option<&str> = None;
    for key in files.keys() {
        let Some((first, _)) = key.split_once('/') else {
            return files;
        };
        match top {
            None => top = Some(first),
            Some(t) if t == first => {}
            Some(_) => return files,
        }
    }
    let Some(top) = top.map(|t| format!("{t}/")) else {
        return files;
    };
    files
        .into_iter()
        .map(|(k, v)| (k.strip_prefix(&top).unwrap_or(&k).to_string(), v))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entry_names_are_cleaned_or_refused() {
        assert_eq!(
            clean_entry_name("./frames//000000.png").unwrap(),
            "frames/000000.png"
        );
        for bad in ["../x", "a/../../x", "/etc/passwd", "C:/x", "..\\x", "a\0b"] {
            assert!(
                matches!(clean_entry_name(bad), Err(CaptureError::UnsafeEntry { ref entry, .. }) if entry == bad),
                "{bad}"
            );
        }
    }

    #[test]
    fn capture_json_paths_must_stay_inside() {
        assert!(check_relative_path("frames/000001.png").is_ok());
        assert!(check_relative_path("./frames/a.png").is_ok());
        for bad in ["", "/abs.png", "../up.png", "a/../../b.png", "a\\b.png"] {
            assert!(check_relative_path(bad).is_err(), "{bad}");
        }
        assert_eq!(normalize("./frames//a.png"), "frames/a.png");
    }

    #[test]
    fn single_top_folder_is_stripped_only_when_unambiguous() {
        let make = |keys: &[&str]| -> BTreeMap<String, Vec<u8>> {
            keys.iter().map(|k| (k.to_string(), vec![])).collect()
        };
        let s = strip_single_top_folder(make(&["cap/capture.json", "cap/frames/0.png"]));
        assert!(s.contains_key("capture.json") && s.contains_key("frames/0.png"));
        let s = strip_single_top_folder(make(&["a/capture.json", "b/x.png"]));
        assert!(s.contains_key("a/capture.json"));
        let s = strip_single_top_folder(make(&["capture.json", "x/capture.json"]));
        assert!(s.contains_key("x/capture.json"));
    }
}
