//! What a tracking stream (`camreg track --out track.jsonl`) says now: its last frame, read
//! back, and the gate that lets positioning act on a registration only while the tracker says
//! the head is where it was registered.

use std::path::Path;

use super::State;
use crate::geometry::Iso3;
use crate::{Error, Result};

/// The last frame of a tracking stream.
#[derive(Debug, Clone)]
pub struct Latest {
    pub frame: usize,
    pub t_s: f64,
    pub state: State,
    pub reason: Option<String>,
    /// The pose of the last frame that had one (not lost), with its frame.
    pub base_from_ct: Option<(usize, Iso3)>,
    pub max_displacement_mm: f64,
}

/// Reads the last frame of the JSON-lines stream at `path` (the summary line is skipped).
/// Errors name the file and the line: not JSON lines of `camreg track`, no frame.
pub fn latest(path: &Path) -> Result<Latest> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out: Option<Latest> = None;
    for (k, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let at = || format!("{} line {}", path.display(), k + 1);
        let v: serde_json::Value = serde_json::from_str(line)
            .map_err(|e| Error::invalid(at(), format!("not JSON: {e}")))?;
        if v.get("summary").is_some() {
            continue;
        }
        let state = match v.get("state").and_then(|s| s.as_str()) {
            Some("tracking") => State::Tracking,
            Some("moved") => State::Moved,
            Some("lost") => State::Lost,
            other => {
                return Err(Error::invalid(
                    at(),
                    format!("has no tracking state (tracking, moved, lost): {other:?}"),
                ))
            }
        };
        let frame = v.get("frame").and_then(|f| f.as_u64()).unwrap_or(k as u64) as usize;
        let pose = match v.get("T_base_ct") {
            Some(t) if !t.is_null() => Some((frame, crate::io::json::iso_from_value(t, &at())?)),
            _ => None,
        };
        let previous = out.as_ref().and_then(|o| o.base_from_ct);
        out = Some(Latest {
            frame,
            t_s: v.get("t_s").and_then(|t| t.as_f64()).unwrap_or(f64::NAN),
            state,
            reason: v.get("reason").and_then(|r| r.as_str()).map(str::to_string),
            base_from_ct: pose.or(previous),
            max_displacement_mm: v
                .get("max_displacement_mm")
                .and_then(|d| d.as_f64())
                .unwrap_or(0.0),
        });
    }
    out.ok_or_else(|| Error::invalid(path.display().to_string(), "holds no tracked frame"))
}

/// Whether to act on the registration given what the tracker says now: `Ok(None)` while it is
/// `tracking` (the registration holds); with `follow`, the tracked pose of its last frame when
/// it says `moved`; an error when it is `lost` (nothing to act on), or `moved` without
/// `follow`.
pub fn require_still(l: &Latest, file: &str, action: &str, follow: bool) -> Result<Option<Iso3>> {
    let why = l.reason.as_deref().unwrap_or("");
    match l.state {
        State::Tracking => Ok(None),
        State::Moved if follow => match l.base_from_ct {
            Some((frame, t)) => {
                tracing::warn!(
                    "{file}: the patient moved ({why}); --follow: taking the tracked pose of frame {frame} instead of the registration"
                );
                Ok(Some(t))
            }
            None => Err(Error::invalid(file, "says moved but holds no tracked pose")),
        },
        State::Moved => Err(Error::invalid(
            "tracking",
            format!(
                "refusing to {action}: {file} says the patient moved at frame {} ({why}); register again, or --follow to take the tracked pose",
                l.frame
            ),
        )),
        State::Lost => Err(Error::invalid(
            "tracking",
            format!(
                "refusing to {action}: {file} has lost the head at frame {} ({why})",
                l.frame
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stream(lines: &[&str]) -> (tempfile::TempDir, std::path::PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("t.jsonl");
        std::fs::write(&p, lines.join("\n")).unwrap();
        (d, p)
    }

    const POSE: &str = "[[1,0,0,5],[0,1,0,0],[0,0,1,0],[0,0,0,1]]";

    #[test]
    fn the_last_frame_decides_and_a_lost_one_keeps_the_pose_before() {
        let a = format!(
            r#"{{"frame":0,"t_s":0,"state":"tracking","T_base_ct":{POSE},"max_displacement_mm":0}}"#
        );
        let b = r#"{"frame":1,"t_s":0.03,"state":"lost","reason":"hidden","T_base_ct":null}"#;
        let (_d, p) = stream(&[&a, b, r#"{"summary":{"frames":2}}"#]);
        let l = latest(&p).unwrap();
        assert_eq!((l.frame, l.state), (1, State::Lost));
        assert_eq!(l.base_from_ct.unwrap().0, 0);
        let e = require_still(&l, "t.jsonl", "position the robot", true).unwrap_err();
        assert!(
            e.to_string().contains("lost the head at frame 1 (hidden)"),
            "{e}"
        );
        // tracking: the registration holds; moved: refused unless followed
        let (_d, p) = stream(&[&a]);
        assert_eq!(
            require_still(&latest(&p).unwrap(), "t", "x", false).unwrap(),
            None
        );
        let m = format!(
            r#"{{"frame":4,"state":"moved","reason":"a target moved 2 mm","T_base_ct":{POSE}}}"#
        );
        let (_d, p) = stream(&[&a, &m]);
        let l = latest(&p).unwrap();
        let e = require_still(&l, "t", "position the robot", false).unwrap_err();
        assert!(e.to_string().contains("moved at frame 4"), "{e}");
        let t = require_still(&l, "t", "position the robot", true)
            .unwrap()
            .unwrap();
        assert_eq!(t.translation.vector.x, 5.0);
    }

    #[test]
    fn files_that_are_not_a_stream_are_named() {
        let (_d, p) = stream(&["{\"frame\":0}"]);
        assert!(latest(&p).unwrap_err().to_string().contains("line 1"));
        let (_d, p) = stream(&["not json"]);
        assert!(latest(&p).unwrap_err().to_string().contains("not JSON"));
        let (_d, p) = stream(&[r#"{"summary":{}}"#]);
        assert!(latest(&p)
            .unwrap_err()
            .to_string()
            .contains("no tracked frame"));
    }
}
