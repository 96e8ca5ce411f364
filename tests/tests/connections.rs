//! Connections that never finish their headers: closed after the header-read timeout, and no
//! obstacle to a shutdown.

use oga_e2e::*;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

/// A connection that sends the start of a request and never its end.
fn stalled(server: &TestServer) -> TcpStream {
    let address = server.url.trim_start_matches("http://");
    let mut s = TcpStream::connect(address).unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: oga\r\nX-Slow: 1\r\n")
        .unwrap();
    s
}

fn healthy(server: &TestServer) -> bool {
    reqwest::blocking::Client::new()
        .get(format!("{}/healthz", server.url))
        .timeout(Duration::from_secs(5))
        .send()
        .is_ok_and(|r| r.status().is_success())
}

#[test]
fn a_connection_that_never_finishes_its_headers_is_closed_after_the_timeout() {
    let dir = temp_dir("stalled");
    let server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    let t0 = Instant::now();
    let mut held: Vec<TcpStream> = (0..20).map(|_| stalled(&server)).collect();
    assert!(healthy(&server), "the stalled connections block /healthz");
    let limit = oga_server::connections::HEADER_READ_TIMEOUT + Duration::from_secs(10);
    for s in &mut held {
        s.set_read_timeout(Some(limit)).unwrap();
        let mut buf = [0u8; 512];
        // The server closes the connection (end of stream), perhaps after a 408 answer.
        loop {
            match s.read(&mut buf) {
                Ok(0) => break,
                Ok(_) => continue,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => break,
                Err(e) => panic!("still open after {:?}: {e}", t0.elapsed()),
            }
        }
    }
    let took = t0.elapsed();
    assert!(
        took >= oga_server::connections::HEADER_READ_TIMEOUT - Duration::from_secs(1),
        "closed before the timeout, after {took:?}"
    );
    assert!(healthy(&server));
}

#[test]
fn sigterm_ends_the_server_within_its_grace_while_a_request_waits_for_its_body() {
    let dir = temp_dir("stalled-shutdown");
    let mut server = TestServer::start(&dir.join("oga.db"), ServerOptions::default());
    // A whole request head, and never the 100 bytes of body it announces: a request in flight.
    let address = server.url.trim_start_matches("http://");
    let mut held = TcpStream::connect(address).unwrap();
    held.write_all(
        b"POST /v1/jobs HTTP/1.1\r\nHost: oga\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{",
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let t0 = Instant::now();
    // SAFETY: sends SIGTERM to the server process this test started.
    let sent = unsafe { libc::kill(server.child.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(sent, 0);
    let deadline = t0 + oga_server::connections::SHUTDOWN_GRACE + Duration::from_secs(5);
    loop {
        if let Some(status) = server.child.try_wait().unwrap() {
            assert!(status.success(), "{status}");
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the server did not end within its grace"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(held);
}
