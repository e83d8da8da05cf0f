//! The safety gate: what acts on a registration (positioning the robot, sending it to a
//! navigation system) acts only on one that says, consistently, that it is good. A missing
//! verdict, a top-level verdict other than `ok`, a fine stage that did not converge or an
//! anatomy check that failed all refuse, unless the user forces it (and it is logged).

use crate::{Error, Result};

/// True when the JSON `v` is a camreg registration result (it holds `T_base_ct` or `T_ct_base`
/// or a `verdict`).
pub fn is_registration(v: &serde_json::Value) -> bool {
    ["T_base_ct", "T_ct_base", "verdict"]
        .iter()
        .any(|k| v.get(k).is_some())
}

/// Why the registration result `v` (read from `file`) is not one to act on; `Ok` when it is.
pub fn check(v: &serde_json::Value, file: &str) -> Result<()> {
    let refuse = |why: String| Err(Error::invalid(file.to_string(), why));
    match v.get("verdict") {
        None => return refuse("has no \"verdict\": not a checked registration".into()),
        Some(serde_json::Value::String(s)) if s == "ok" => {}
        Some(other) => return refuse(format!("its verdict is {other}, not \"ok\"")),
    }
    if let Some(f) = v.get("fine") {
        if f.get("converged").and_then(|c| c.as_bool()) == Some(false) {
            return refuse("its fine registration did not converge".into());
        }
        match f.get("verdict").and_then(|c| c.as_str()) {
            None | Some("ok") => {}
            Some(other) => return refuse(format!("its fine registration says \"{other}\"")),
        }
    }
    if let Some(a) = v.get("anatomy").and_then(|a| a.get("verdict")) {
        if !a.is_null() {
            return refuse(format!("its anatomy check says {a}"));
        }
    }
    Ok(())
}

/// [`check`], or with `force` a logged warning instead of the refusal; `action` says what is
/// about to be done ("position the robot"). Returns whether the gate was forced.
pub fn require(v: &serde_json::Value, file: &str, action: &str, force: bool) -> Result<bool> {
    match check(v, file) {
        Ok(()) => Ok(false),
        Err(e) if force => {
            tracing::warn!("--force-unverified: going on to {action} although {e}");
            Ok(true)
        }
        Err(e) => Err(Error::invalid(
            "registration",
            format!("refusing to {action}: {e} (--force-unverified overrides, and is logged)"),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn only_a_consistent_ok_passes() {
        let good = json!({"verdict": "ok", "T_base_ct": [], "fine": {"converged": true, "verdict": "ok"}, "anatomy": {"verdict": null}});
        assert!(check(&good, "r.json").is_ok());
        for (bad, says) in [
            (json!({"T_base_ct": []}), "no \"verdict\""),
            (json!({"verdict": "mirrored"}), "mirrored"),
            (json!({"verdict": "ok with warnings"}), "not \"ok\""),
            (json!({"verdict": null}), "not \"ok\""),
            (
                json!({"verdict": "ok", "fine": {"converged": false}}),
                "did not converge",
            ),
            (
                json!({"verdict": "ok", "fine": {"verdict": "not_converged"}}),
                "not_converged",
            ),
            (
                json!({"verdict": "ok", "anatomy": {"verdict": "moved"}}),
                "moved",
            ),
        ] {
            let e = check(&bad, "r.json").unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("r.json"), "{e}");
            assert!(require(&bad, "r.json", "position the robot", false).is_err());
            assert!(require(&bad, "r.json", "position the robot", true).unwrap());
        }
        assert!(!require(&good, "r.json", "x", false).unwrap());
        assert!(is_registration(&good) && !is_registration(&json!({"matrix": []})));
    }
}
