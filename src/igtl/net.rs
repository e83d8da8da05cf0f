//! OpenIGTLink over TCP with plain blocking sockets and one thread of the caller's: a
//! navigation link carries a few messages a second on one or two connections, so an async
//! runtime would add weight without need. Reads have a timeout, bodies are sized only after
//! the header passed its checks, and a bad message is answered with a STATUS error (or the
//! connection is closed when the stream cannot be resynchronised).

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

use super::{decode, encode, parse_header, Body, IgtlError, Message, HEADER_SIZE};

/// OpenIGTLink STATUS codes used in replies.
pub mod status {
    pub const OK: u16 = 1;
    pub const OVERFLOW: u16 = 8;
    pub const CHECKSUM_ERROR: u16 = 9;
    pub const ILLEGAL_INSTRUCTION: u16 = 12;
    pub const UNKNOWN_VERSION: u16 = 17;
}

fn io(e: std::io::Error) -> IgtlError {
    IgtlError::Io(e.to_string())
}

/// Reads one message. `Ok(None)` when the peer closed the connection between messages.
pub fn read_message(r: &mut impl Read, max_body: u64) -> Result<Option<Message>, IgtlError> {
    let mut h = [0u8; HEADER_SIZE];
    let mut got = 0;
    while got < HEADER_SIZE {
        match r.read(&mut h[got..]) {
            Ok(0) if got == 0 => return Ok(None),
            Ok(0) => {
                return Err(IgtlError::Truncated {
                    what: "header",
                    needed: HEADER_SIZE,
                    got,
                })
            }
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(io(e)),
        }
    }
    let header = parse_header(&h, max_body)?;
    let mut body = vec![0u8; header.body_size as usize];
    r.read_exact(&mut body).map_err(|_| IgtlError::Truncated {
        what: "body",
        needed: header.body_size as usize,
        got: 0,
    })?;
    decode(&header, &body).map(Some)
}

/// Writes one message.
pub fn send(w: &mut impl Write, m: &Message) -> Result<(), IgtlError> {
    w.write_all(&encode(m)).and_then(|_| w.flush()).map_err(io)
}

/// Connects to `host:port` within `timeout`.
pub fn connect(host: &str, port: u16, timeout: Duration) -> Result<TcpStream, IgtlError> {
    let addrs: Vec<_> = (host, port)
        .to_socket_addrs()
        .map_err(|e| IgtlError::Io(format!("{host}:{port}: {e}")))?
        .collect();
    let mut last = None;
    for a in addrs {
        match TcpStream::connect_timeout(&a, timeout) {
            Ok(s) => {
                s.set_read_timeout(Some(timeout)).map_err(io)?;
                s.set_nodelay(true).map_err(io)?;
                return Ok(s);
            }
            Err(e) => last = Some(e),
        }
    }
    Err(IgtlError::Io(format!(
        "{host}:{port}: {}",
        last.map(|e| e.to_string())
            .unwrap_or_else(|| "no address".into())
    )))
}

/// How a listening session ended.
#[derive(Debug, Clone, PartialEq)]
pub struct ListenReport {
    pub received: usize,
    /// Bad messages met (each answered with a STATUS error).
    pub rejected: Vec<String>,
    pub timed_out: bool,
}

/// Accepts connections on `listener` one after another and hands each good message to
/// `on_message`, until `count` messages arrived or `deadline` passed. Bad messages are
/// answered with STATUS; a stream that cannot be resynchronised is closed.
pub fn listen(
    listener: &TcpListener,
    count: Option<usize>,
    deadline: Option<Instant>,
    max_body: u64,
    mut on_message: impl FnMut(Message),
) -> Result<ListenReport, IgtlError> {
    listener.set_nonblocking(true).map_err(io)?;
    let mut report = ListenReport {
        received: 0,
        rejected: Vec::new(),
        timed_out: false,
    };
    let done = |r: &ListenReport| count.is_some_and(|c| r.received >= c);
    while !done(&report) {
        if deadline.is_some_and(|d| Instant::now() > d) {
            report.timed_out = true;
            break;
        }
        let mut stream = match listener.accept() {
            Ok((s, _)) => s,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(10));
                continue;
            }
            Err(e) => return Err(io(e)),
        };
        stream.set_nonblocking(false).map_err(io)?;
        stream
            .set_read_timeout(Some(Duration::from_millis(200)))
            .map_err(io)?;
        while !done(&report) {
            if deadline.is_some_and(|d| Instant::now() > d) {
                report.timed_out = true;
                return Ok(report);
            }
            match read_message(&mut stream, max_body) {
                Ok(Some(m)) => {
                    report.received += 1;
                    on_message(m);
                }
                Ok(None) => break,
                Err(IgtlError::Io(e))
                    if e.contains("would block")
                        || e.contains("timed out")
                        || e.contains("Resource temporarily") =>
                {
                    continue;
                }
                Err(e) => {
                    let (code, resync) = match &e {
                        IgtlError::Crc { .. } => (status::CHECKSUM_ERROR, true),
                        IgtlError::Body { .. } => (status::ILLEGAL_INSTRUCTION, true),
                        IgtlError::Oversized { .. } => (status::OVERFLOW, false),
                        IgtlError::Header(m) if m.contains("version") => {
                            (status::UNKNOWN_VERSION, false)
                        }
                        _ => (status::ILLEGAL_INSTRUCTION, false),
                    };
                    tracing::warn!("OpenIGTLink: rejected a message: {e}");
                    report.rejected.push(e.to_string());
                    let reply = Message::new(
                        "camreg",
                        Body::Status {
                            code,
                            subcode: 0,
                            error_name: "camreg".into(),
                            message: e.to_string(),
                        },
                    );
                    let _ = send(&mut stream, &reply);
                    if !resync {
                        break;
                    }
                }
            }
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_delivers_messages_and_answers_bad_ones_with_status() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let client = std::thread::spawn(move || {
            let mut s = connect("127.0.0.1", port, Duration::from_secs(5)).unwrap();
            send(&mut s, &Message::new("A", Body::string("one"))).unwrap();
            // A corrupted body: the server answers with STATUS checksum error and reads on.
            let mut bad = encode(&Message::new("B", Body::string("two")));
            let n = bad.len();
            bad[n - 1] ^= 0x20;
            s.write_all(&bad).unwrap();
            let reply = read_message(&mut s, 1 << 20).unwrap().unwrap();
            send(
                &mut s,
                &Message::new(
                    "C",
                    Body::transform(&[
                        [1.0, 0.0, 0.0, 5.0],
                        [0.0, 1.0, 0.0, 6.0],
                        [0.0, 0.0, 1.0, 7.0],
                        [0.0; 4],
                    ]),
                ),
            )
            .unwrap();
            reply
        });
        let mut got = Vec::new();
        let r = listen(
            &listener,
            Some(2),
            Some(Instant::now() + Duration::from_secs(10)),
            1 << 20,
            |m| got.push(m),
        )
        .unwrap();
        let reply = client.join().unwrap();
        assert_eq!(r.received, 2);
        assert_eq!(r.rejected.len(), 1);
        assert_eq!(got[0].device, "A");
        assert_eq!(got[1].body.matrix().unwrap()[1][3], 6.0);
        match reply.body {
            Body::Status { code, .. } => assert_eq!(code, status::CHECKSUM_ERROR),
            b => panic!("expected STATUS, got {b:?}"),
        }
    }
}
