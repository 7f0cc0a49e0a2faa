//! Result folders built under hidden names and renamed into place at the end
//! ([`Staging::commit`]), so that an error leaves the previous results untouched; folders
//! left by a process that no longer runs are cleaned up.

use super::*;

/// Result folders under construction in one output folder.
pub struct Staging {
    out: PathBuf,
    pending: Vec<(tempfile::TempDir, String)>,
    cleanup: Option<Cleanup>,
}

/// The process that made a staging folder `.<name>.partial-<pid>-<random>` or
/// `.<name>.old-<pid>` ([`Staging`]), from its file name.
fn staging_pid(file_name: &str) -> Option<Option<u32>> {
    let rest = file_name.strip_prefix('.')?;
    let tail = [".partial-", ".old-"]
        .iter()
        .find_map(|m| rest.rfind(m).map(|i| &rest[i + m.len()..]))?;
    Some(tail.split('-').next().and_then(|p| p.parse().ok()))
}

/// Whether process `pid` runs (Linux: it has a /proc entry and is not a zombie, a killed
/// process its parent has not reaped yet).
pub fn process_runs(pid: u32) -> bool {
    fs::read_to_string(Path::new("/proc").join(pid.to_string()).join("stat")).is_ok_and(|stat| {
        // `pid (comm) state ...`; comm may hold spaces and parentheses.
        let state = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next());
        !matches!(state, Some("Z" | "X"))
    })
}

impl Staging {
    /// The staging of results in `out`. Staging folders that an earlier run left there (it
    /// was killed) are removed, unless the process that made them is still running.
    pub fn new(out: &Path, cleanup: Option<Cleanup>) -> std::io::Result<Staging> {
        fs::create_dir_all(out)?;
        for e in fs::read_dir(out)? {
            let e = e?;
            let name = e.file_name().to_string_lossy().into_owned();
            let stale = match staging_pid(&name) {
                None => false,
                // An older cradle's folder has no process id: stale.
                Some(None) => true,
                Some(Some(pid)) => pid != std::process::id() && !process_runs(pid),
            };
            if stale && e.file_type()?.is_dir() {
                fs::remove_dir_all(e.path())?;
                eprintln!(
                    "note: removed {}, left by an interrupted run",
                    e.path().display()
                );
            }
        }
        Ok(Staging {
            out: out.to_path_buf(),
            pending: Vec::new(),
            cleanup,
        })
    }

    /// A new hidden folder for scenario `name`, inside the output folder (same filesystem,
    /// so the final rename is atomic). Removed on drop unless committed, and by the
    /// interrupt handler ([`RunOptions::cleanup`]).
    pub fn folder(&mut self, name: &str) -> std::io::Result<PathBuf> {
        let dir = tempfile::Builder::new()
            .prefix(&format!(".{name}.partial-{}-", std::process::id()))
            .tempdir_in(&self.out)?;
        let p = dir.path().to_path_buf();
        if let Some(c) = &self.cleanup {
            c.lock().unwrap_or_else(|e| e.into_inner()).push(p.clone());
        }
        self.pending.push((dir, name.to_string()));
        Ok(p)
    }

    /// Moves every staged folder to `<out>/<name>`, replacing an older result; under the
    /// cleanup lock, so that an interrupt waits until every folder is in place.
    pub fn commit(mut self) -> std::io::Result<Vec<PathBuf>> {
        let cleanup = self.cleanup.take();
        let mut guard = cleanup
            .as_ref()
            .map(|c| c.lock().unwrap_or_else(|e| e.into_inner()));
        let mut done = Vec::new();
        for (dir, name) in std::mem::take(&mut self.pending) {
            let target = self.out.join(&name);
            let staged = dir.keep();
            if let Some(list) = guard.as_mut() {
                list.retain(|p| *p != staged);
            }
            if target.exists() {
                let old = self.out.join(format!(".{name}.old-{}", std::process::id()));
                fs::rename(&target, &old)?;
                fs::rename(&staged, &target)?;
                fs::remove_dir_all(&old)?;
            } else {
                fs::rename(&staged, &target)?;
            }
            done.push(target);
        }
        Ok(done)
    }
}

/// Writes a file inside a staging folder.
pub fn write_file(dir: &Path, name: &str, bytes: &[u8]) -> std::io::Result<()> {
    fs::write(dir.join(name), bytes)
}
