//! Storage faults: a server whose disk fills answers 503, loses nothing it had stored, and writes
//! again as soon as there is space, without a restart. The full disk is a file-size limit
//! (`RLIMIT_FSIZE`) set on the running server, which needs no privileges and no tmpfs.

use oga_e2e::*;
use oga_engine::search::Case;
use std::time::{Duration, Instant};

/// Sets the running process `pid`'s file-size limit to `bytes` (`None`: unlimited).
fn limit_file_size(pid: u32, bytes: Option<u64>) {
    let value = bytes.unwrap_or(libc::RLIM_INFINITY);
    let limit = libc::rlimit {
        rlim_cur: value,
        rlim_max: libc::RLIM_INFINITY,
    };
    // SAFETY: `prlimit` reads `limit` and writes nothing (the old limit is not asked for); it
    // changes only the limit of the server process this test started.
    let r = unsafe {
        libc::prlimit(
            pid as libc::pid_t,
            libc::RLIMIT_FSIZE,
            &limit,
            std::ptr::null_mut(),
        )
    };
    assert_eq!(r, 0, "prlimit: {}", std::io::Error::last_os_error());
}

fn health(server: &TestServer) -> u16 {
    reqwest::blocking::get(format!("{}/healthz", server.url))
        .unwrap()
        .status()
        .as_u16()
}

#[test]
fn a_full_disk_answers_503_keeps_what_was_stored_and_writes_again_once_space_is_back() {
    if postgres_cluster().is_some() {
        // The file-size limit is the server process's own; PostgreSQL writes in its own.
        eprintln!("skipped on PostgreSQL: this test fills the SQLite file of the server");
        return;
    }
    let dir = temp_dir("full-disk");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let client = server.client();
    let spec = |name: &str| {
        let mut v = serde_json::to_value(wave_job(Case::Kf, 500)).unwrap();
        v["name"] = name.into();
        v.to_string()
    };
    let first = client.submit_json(&spec("before"), None).unwrap();
    let largest = || {
        ["oga.db", "oga.db-wal", "oga.db-shm"]
            .iter()
            .filter_map(|f| std::fs::metadata(dir.join(f)).ok())
            .map(|m| m.len())
            .max()
            .unwrap()
    };
    limit_file_size(server.child.id(), Some(largest() + 64 * 1024));
    let mut accepted = vec![first.id.clone()];
    let mut refusal = None;
    for i in 0..2_000 {
        match client.submit_json(&spec(&format!("fill-{i}")), None) {
            Ok(job) => accepted.push(job.id),
            Err(e) => {
                refusal = Some(e);
                break;
            }
        }
    }
    let refusal = refusal.expect("2 000 submits fit in 64 KiB");
    let problem = refusal.problem().unwrap_or_else(|| panic!("{refusal}"));
    assert_eq!(problem.status, 503, "{problem:?}");
    assert!(
        problem.type_.ends_with("storage-unavailable"),
        "{problem:?}"
    );
    // The failed write left room in the journal that a small write may still use; with the
    // limit at 0 every write fails, and the server says so.
    limit_file_size(server.child.id(), Some(0));
    assert_eq!(health(&server), 503, "healthy while writes fail");
    // The server is still up (not killed by SIGXFSZ), and reads work.
    assert_eq!(client.job(&first.id).unwrap().id, first.id);

    limit_file_size(server.child.id(), None);
    let deadline = Instant::now() + Duration::from_secs(20);
    while health(&server) != 200 {
        assert!(Instant::now() < deadline, "writes did not come back");
        std::thread::sleep(Duration::from_millis(100));
    }
    let after = client.submit_json(&spec("after"), None).unwrap();
    accepted.push(after.id);
    for id in &accepted {
        assert_eq!(&client.job(id).unwrap().id, id, "job {id} lost");
    }
    let listed = client.list(None, 100).unwrap();
    assert_eq!(listed.jobs.len(), accepted.len().min(100));
}
