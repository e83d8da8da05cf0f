//! Serving views over HTTP (tiny_http): `camreg view --serve` and `camreg guide`. Read-only
//! GETs of a page and the files it links; anything else is refused. A [`Feed`] streams the
//! latest of a changing JSON value to every client as Server-Sent Events (one JSON object per
//! `data:` line), written by hand: tiny_http has no SSE and an event stream is a few lines.

use std::collections::HashMap;
use std::io::Write;
use std::path::PathBuf;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use crate::{Error, Result};

/// What a server answers: fixed bodies by path, and files read on request.
#[derive(Debug, Default, Clone)]
pub struct Site {
    bodies: HashMap<String, (&'static str, Vec<u8>)>,
    files: HashMap<String, PathBuf>,
}

impl Site {
    /// A body at `path` (e.g. `/`) with its content type.
    pub fn body(&mut self, path: &str, content_type: &'static str, bytes: Vec<u8>) -> &mut Self {
        self.bodies.insert(path.to_string(), (content_type, bytes));
        self
    }

    /// A file on disk at `path`, read when asked for.
    pub fn file(&mut self, path: &str, file: PathBuf) -> &mut Self {
        self.files.insert(path.to_string(), file);
        self
    }

    /// The status, content type and body for a GET of `path` (the query is ignored).
    pub fn answer(&self, path: &str) -> (u16, &'static str, Vec<u8>) {
        let path = path.split('?').next().unwrap_or("/");
        if let Some((ct, b)) = self.bodies.get(path) {
            return (200, ct, b.clone());
        }
        if let Some(f) = self.files.get(path) {
            return match std::fs::read(f) {
                Ok(b) => (200, "application/octet-stream", b),
                Err(e) => (
                    500,
                    "text/plain",
                    format!("{}: {e}", f.display()).into_bytes(),
                ),
            };
        }
        (404, "text/plain", format!("{path}: not here").into_bytes())
    }
}

/// A listening server on `addr` (`HOST:PORT`; port 0 picks one).
pub fn bind(addr: &str) -> Result<tiny_http::Server> {
    tiny_http::Server::http(addr)
        .map_err(|e| Error::invalid(format!("serve {addr}"), format!("cannot listen: {e}")))
}

/// The address a server listens on, as `http://HOST:PORT`.
pub fn url_of(server: &tiny_http::Server) -> String {
    match server.server_addr() {
        tiny_http::ListenAddr::IP(a) => format!("http://{a}"),
        #[allow(unreachable_patterns)]
        other => format!("{other:?}"),
    }
}

/// Answers requests from `site` until the process ends.
pub fn serve(server: &tiny_http::Server, site: &Site) -> Result<()> {
    for req in server.incoming_requests() {
        respond(req, site);
    }
    Ok(())
}

/// Answers one request from `site` (GET and HEAD only).
pub fn respond(req: tiny_http::Request, site: &Site) {
    let (status, ct, body) = match req.method() {
        tiny_http::Method::Get | tiny_http::Method::Head => site.answer(req.url()),
        _ => (405, "text/plain", b"read-only: GET only".to_vec()),
    };
    let header = tiny_http::Header::from_bytes(&b"Content-Type"[..], ct.as_bytes());
    let mut resp = tiny_http::Response::from_data(body).with_status_code(status);
    if let Ok(h) = header {
        resp = resp.with_header(h);
    }
    if let Err(e) = req.respond(resp) {
        tracing::debug!("a client went away: {e}");
    }
}

/// The latest JSON message of a live source, shared between the producer and the clients.
#[derive(Debug, Clone, Default)]
pub struct Feed {
    inner: Arc<(Mutex<FeedState>, Condvar)>,
}

#[derive(Debug, Default)]
struct FeedState {
    seq: u64,
    latest: Option<String>,
    closed: bool,
}

impl Feed {
    /// Replaces the latest message (one JSON text, no newline) and wakes the clients.
    pub fn publish(&self, json: String) {
        self.put(json, false);
    }

    /// Publishes a last message; clients get it and their streams end.
    pub fn close(&self, last: String) {
        self.put(last, true);
    }

    /// The message and whether it is the last, in one step: a client that reads the last
    /// message also reads that the feed closed.
    fn put(&self, json: String, last: bool) {
        let (m, cv) = &*self.inner;
        if let Ok(mut s) = m.lock() {
            s.seq += 1;
            s.latest = Some(json.replace('\n', " "));
            s.closed |= last;
        }
        cv.notify_all();
    }

    /// The latest message, if any.
    pub fn latest(&self) -> Option<String> {
        self.inner.0.lock().ok().and_then(|s| s.latest.clone())
    }

    /// The next message after `seen` (its sequence number), waiting up to `wait`; `None` on
    /// timeout; `Some((seq, msg, closed))` otherwise.
    fn next_after(&self, seen: u64, wait: Duration) -> Option<(u64, String, bool)> {
        let (m, cv) = &*self.inner;
        let guard = m.lock().ok()?;
        let (s, _) = cv
            .wait_timeout_while(guard, wait, |s| s.seq <= seen && !s.closed)
            .ok()?;
        if s.seq <= seen && !s.closed {
            return None;
        }
        // (a closed feed ends every stream, with its last message)
        s.latest.clone().map(|l| (s.seq, l, s.closed))
    }

    /// Streams the feed to `req` as `text/event-stream` until the client goes or the feed
    /// closes: at most one event per `min_interval` (the latest one), a comment every 10 s so a
    /// gone client is noticed. The body is chunked, so that a closed feed ends the response.
    pub fn stream(&self, req: tiny_http::Request, min_interval: Duration) {
        let mut w = req.into_writer();
        let head = "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\n\
                    Cache-Control: no-cache\r\nTransfer-Encoding: chunked\r\n\r\n";
        let chunk = |w: &mut Box<dyn Write + Send>, text: &str| {
            write!(w, "{:x}\r\n{text}\r\n", text.len()).and_then(|_| w.flush())
        };
        if w.write_all(head.as_bytes())
            .and_then(|_| w.flush())
            .is_err()
        {
            return;
        }
        let mut seen = 0;
        loop {
            let started = Instant::now();
            let sent = match self.next_after(seen, Duration::from_secs(10)) {
                Some((seq, msg, closed)) => {
                    seen = seq;
                    let r = chunk(&mut w, &format!("data: {msg}\n\n"));
                    if closed {
                        let _ = w.write_all(b"0\r\n\r\n").and_then(|_| w.flush());
                        return;
                    }
                    r
                }
                None => chunk(&mut w, ": still here\n\n"),
            };
            if sent.is_err() {
                tracing::debug!("an event-stream client went away");
                return;
            }
            if let Some(rest) = min_interval.checked_sub(started.elapsed()) {
                std::thread::sleep(rest);
            }
        }
    }
}

/// Answers requests from `site` and streams `feed` at `events_path` (one thread per stream)
/// and its latest message at `latest_path`, until the process ends.
pub fn serve_with_feed(
    server: Arc<tiny_http::Server>,
    site: Site,
    feed: Feed,
    events_path: &'static str,
    latest_path: &'static str,
    min_interval: Duration,
) {
    for req in server.incoming_requests() {
        let path = req.url().split('?').next().unwrap_or("/").to_string();
        let get = matches!(req.method(), tiny_http::Method::Get);
        if get && path == events_path {
            let feed = feed.clone();
            std::thread::spawn(move || feed.stream(req, min_interval));
        } else if get && path == latest_path {
            let body = feed.latest().unwrap_or_else(|| "null".into()).into_bytes();
            let mut one = Site::default();
            one.body(latest_path, "application/json", body);
            respond(req, &one);
        } else {
            respond(req, &site);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_site_answers_its_paths_and_refuses_others() {
        let mut s = Site::default();
        s.body("/", "text/html", b"<p>hi</p>".to_vec());
        assert_eq!(s.answer("/?x=1").0, 200);
        assert_eq!(s.answer("/nope").0, 404);
        s.file("/gone", PathBuf::from("/no/such/file"));
        assert_eq!(s.answer("/gone").0, 500);
    }

    /// Two clients of a feed both get the latest message; a closed feed ends their streams.
    #[test]
    fn a_feed_streams_the_latest_message_to_every_client() {
        use std::io::{BufRead, BufReader};
        let server = Arc::new(bind("127.0.0.1:0").unwrap());
        let url = url_of(&server);
        let addr = url.trim_start_matches("http://").to_string();
        let feed = Feed::default();
        {
            let (server, feed) = (server.clone(), feed.clone());
            std::thread::spawn(move || {
                serve_with_feed(
                    server,
                    Site::default(),
                    feed,
                    "/events",
                    "/state",
                    Duration::ZERO,
                )
            });
        }
        let open = || {
            let mut s = std::net::TcpStream::connect(&addr).unwrap();
            s.write_all(b"GET /events HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                .unwrap();
            BufReader::new(s)
        };
        let (mut a, mut b) = (open(), open());
        let data_lines = |r: &mut BufReader<std::net::TcpStream>| {
            let mut out = Vec::new();
            // to the chunked body's last chunk: the server keeps the connection, as HTTP/1.1
            // may, so the stream ends there and not at a close
            for line in r.lines() {
                let line = line.unwrap();
                if line == "0" {
                    break;
                }
                if let Some(d) = line.strip_prefix("data: ") {
                    out.push(d.to_string());
                }
            }
            out
        };
        // both clients are connected once each has its headers
        for r in [&mut a, &mut b] {
            let mut line = String::new();
            r.read_line(&mut line).unwrap();
            assert!(line.starts_with("HTTP/1.1 200"), "{line}");
        }
        std::thread::sleep(Duration::from_millis(50));
        feed.publish("{\"k\": 1}".into());
        std::thread::sleep(Duration::from_millis(50));
        feed.close("{\"k\": 2}".into());
        for r in [&mut a, &mut b] {
            let got = data_lines(r);
            assert_eq!(
                got.last().map(String::as_str),
                Some("{\"k\": 2}"),
                "{got:?}"
            );
        }
        assert_eq!(feed.latest().as_deref(), Some("{\"k\": 2}"));
    }
}
