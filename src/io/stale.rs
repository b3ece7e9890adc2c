//! After a SIGKILL nothing of rigor can run, so its temporaries stay. The next run that writes
//! into the folder removes them: only names of rigor's own pattern (`.{name}.{pid}-{n}.tmp`,
//! files or folders), and only when that process no longer exists.

use std::path::Path;

/// The process id in a name of rigor's temporary pattern.
fn owner(name: &str) -> Option<u32> {
    let rest = name.strip_prefix('.')?.strip_suffix(".tmp")?;
    let (target, id) = rest.rsplit_once('.')?;
    let (pid, n) = id.split_once('-')?;
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if target.is_empty() || !digits(pid) || !digits(n) {
        return None;
    }
    pid.parse().ok()
}

/// Whether process `pid` exists (also when it is another user's).
#[cfg(unix)]
fn alive(pid: u32) -> bool {
    let Ok(p) = libc::pid_t::try_from(pid) else {
        return true;
    };
    if p <= 0 {
        return true;
    }
    // SAFETY: signal 0 only checks that the process exists and may be signalled.
    if unsafe { libc::kill(p, 0) } == 0 {
        return true;
    }
    std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
}

#[cfg(not(unix))]
fn alive(_pid: u32) -> bool {
    true
}

/// Removes the temporaries of dead rigor processes from `dir`; silent, and never fails (a
/// folder that cannot be read has nothing to sweep).
pub fn sweep(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let me = std::process::id();
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = name.to_str().and_then(owner) else {
            continue;
        };
        if pid == me || alive(pid) {
            continue;
        }
        let path = e.path();
        match e.file_type() {
            Ok(t) if t.is_dir() => {
                let _ = std::fs::remove_dir_all(&path);
            }
            Ok(_) => {
                let _ = std::fs::remove_file(&path);
            }
            Err(_) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_rigor_names_of_dead_processes_go() {
        assert_eq!(owner(".L01.laz.1234-0.tmp"), Some(1234));
        assert_eq!(owner(".a.b.77-12.tmp"), Some(77));
        for other in [
            "L01.laz.1234-0.tmp",
            ".L01.laz.tmp",
            "..1234-0.tmp",
            ".x.12a-0.tmp",
            ".x.12-.tmp",
            ".x.12-0.tmp.laz",
        ] {
            assert_eq!(owner(other), None, "{other}");
        }
        // A process that has exited: a child we waited for.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let names = [
            format!(".L01.laz.{dead}-0.tmp"),
            format!(".rigor.{dead}-3.tmp"),
            format!(".L02.laz.{}-0.tmp", std::process::id()),
            ".L03.laz.1-0.tmp".to_string(), // init is alive
            format!("L04.laz.{dead}-0.tmp"),
            format!(".notes.{dead}.tmp"),
        ];
        for n in &names {
            std::fs::write(d.join(n), b"x").unwrap();
        }
        std::fs::remove_file(d.join(&names[1])).unwrap();
        std::fs::create_dir(d.join(&names[1])).unwrap();
        std::fs::write(d.join(&names[1]).join("inside"), b"x").unwrap();
        sweep(d);
        let mut left: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        let mut want: Vec<String> = names[2..].to_vec();
        want.sort();
        assert_eq!(left, want);
    }
}
