//! The tracker's word in the guide: `camreg track --igtl` streams STRING `TrackingState` and
//! TRANSFORM `CTToBase` (RAS) to the guide, which listens for it. The moment the tracker says
//! `moved` or `lost` the feed says so and no reading is in tolerance; with `follow`, a `moved`
//! head's tracked pose replaces the registration in the readings.

use std::net::TcpListener;
use std::sync::{Arc, Mutex};

use super::status;
use crate::geometry::Iso3;
use crate::igtl::net::read_message;
use crate::igtl::Body;
use crate::view::serve::Feed;

/// What the tracker said last.
#[derive(Debug, Clone, Default)]
pub struct Tracked {
    /// `tracking`, `moved` or `lost`; `None` before its first word.
    pub state: Option<String>,
    /// Its last pose of the head (`T_base_ct`, LPS).
    pub base_from_ct: Option<Iso3>,
    /// Messages read.
    pub messages: u64,
}

impl Tracked {
    /// Whether the readings may say "in tolerance": only while the tracker says `tracking`
    /// (or, before its first word, as without a tracker).
    pub fn holds(&self) -> bool {
        matches!(self.state.as_deref(), None | Some("tracking"))
    }
}

/// Serves the tracker's connections on `listener` (one at a time, for ever): every message
/// updates `shared`; a change to `moved` or `lost` is published on `feed` at once, as a
/// status. Returns only when the listener fails.
pub fn watch(listener: TcpListener, shared: Arc<Mutex<Tracked>>, feed: Feed) {
    for conn in listener.incoming() {
        let Ok(mut s) = conn else { return };
        tracing::info!(
            "the tracker connected from {}",
            s.peer_addr().map_or("?".into(), |a| a.to_string())
        );
        loop {
            let m = match read_message(&mut s, 1 << 20) {
                Ok(Some(m)) => m,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("the tracker's stream: {e}");
                    break;
                }
            };
            let mut t = match shared.lock() {
                Ok(t) => t,
                Err(_) => return,
            };
            t.messages += 1;
            match (&m.body, m.device.as_str()) {
                (Body::String { text, .. }, "TrackingState") => {
                    let changed = t.state.as_deref() != Some(text.as_str());
                    t.state = Some(text.clone());
                    if changed && text != "tracking" {
                        let (state, detail) = match text.as_str() {
                            "moved" => ("moved", "the tracker says the patient moved"),
                            _ => ("tracking-lost", "the tracker has lost the head"),
                        };
                        tracing::warn!("{detail}");
                        feed.publish(status(state, detail));
                    }
                }
                (Body::Transform(_), "CTToBase") => {
                    if let Some(p) = m
                        .body
                        .matrix()
                        .as_ref()
                        .and_then(crate::igtl::base_from_ct_of_ras)
                    {
                        t.base_from_ct = Some(p);
                    }
                }
                _ => {}
            }
        }
        // the tracker went away: its last word stands, but say so
        if let Ok(mut t) = shared.lock() {
            if t.state.as_deref() == Some("tracking") {
                t.state = Some("lost".into());
                feed.publish(status("tracking-lost", "the tracker's stream ended"));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ras_back_to_lps_and_only_tracking_holds() {
        let t = Iso3::new(
            crate::geometry::Vector3::new(5.0, -3.0, 20.0),
            crate::geometry::Vector3::new(0.1, 0.2, -0.3),
        );
        let back = crate::igtl::base_from_ct_of_ras(&crate::igtl::base_from_ras_rows(&t)).unwrap();
        assert!((back.to_homogeneous() - t.to_homogeneous()).norm() < 1e-12);
        let mut k = Tracked::default();
        assert!(k.holds());
        for (s, holds) in [("tracking", true), ("moved", false), ("lost", false)] {
            k.state = Some(s.into());
            assert_eq!(k.holds(), holds, "{s}");
        }
    }
}
