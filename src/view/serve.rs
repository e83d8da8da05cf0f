//! Serving views over HTTP (tiny_http): `camreg view --serve` and `camreg guide`. Read-only
//! GETs of a page and the files it links; anything else is refused.

use std::collections::HashMap;
use std::path::PathBuf;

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
}
