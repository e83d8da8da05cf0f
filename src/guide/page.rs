//! The guide's page: the numbers of the latest reading, an indicator that is green only while
//! the tool is within tolerance (grey when the stream is stale or lost), and the 3D view with
//! the tool axis moving against the planned trajectory on the CT skin. It reads the readings as
//! Server-Sent Events from `events` beside it.

use crate::view::page::{escape, fragment, viewer_script, PageOptions};
use crate::view::Scene;
use crate::Result;

/// Name of the view layer that follows the tool.
pub const TOOL_LAYER: &str = "tool axis (live)";

/// What the page says about the set-up, besides the live figures.
#[derive(Debug, Clone, Default)]
pub struct PageInfo {
    pub title: String,
    /// Lines shown under the title (registration, verdict, plan, tool, tolerance).
    pub notes: Vec<String>,
    /// How far in front of the tool origin its drawn axis reaches (the plan's stand-off, mm).
    pub ahead_mm: f64,
}

/// The page for `scene` (CT frame, holding a [`TOOL_LAYER`] line layer).
pub fn page(info: &PageInfo, scene: &Scene, opts: &PageOptions) -> Result<String> {
    let mut h = String::new();
    h.push_str(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n\
         <link rel=\"icon\" href=\"data:,\">\n",
    );
    h.push_str(&format!(
        "<title>{}</title>\n<style>{STYLE}</style>\n",
        escape(&info.title)
    ));
    h.push_str("</head><body>\n");
    h.push_str(&format!("<h1>{}</h1>\n", escape(&info.title)));
    for n in &info.notes {
        h.push_str(&format!("<p class=\"g-note\">{}</p>\n", escape(n)));
    }
    h.push_str(PANEL);
    h.push_str(&fragment(scene, &format!("frame: {}", scene.frame), opts)?);
    h.push_str(&viewer_script());
    h.push_str(&format!(
        "<script>\nvar CAMREG_GUIDE = {{tool: {}, ahead: {}}};\n{SCRIPT}\n</script>\n",
        serde_json::Value::from(TOOL_LAYER),
        if info.ahead_mm.is_finite() {
            info.ahead_mm
        } else {
            0.0
        },
    ));
    h.push_str(&format!(
        "<p><small>camreg {}: this page only shows; it never commands the robot.</small></p>\n\
         </body></html>\n",
        env!("CARGO_PKG_VERSION")
    ));
    Ok(h)
}

const STYLE: &str = "body{font-family:sans-serif;margin:1em 2em;color:#222}\
.g-note{margin:.2em 0;color:#444}\
#g-panel{display:flex;gap:2em;align-items:flex-start;margin:1em 0}\
#g-indicator{min-width:14em;padding:1em;font:bold 20px sans-serif;color:#fff;text-align:center;\
border-radius:6px;background:#777}\
#g-indicator[data-state=in]{background:#1a9e3a}\
#g-indicator[data-state=out]{background:#c62828}\
#g-indicator[data-state=moved],#g-indicator[data-state=tracking-lost]{background:#e65100}\
#g-figures td{padding:2px 10px;font:16px monospace}\
#g-figures td.n{text-align:right;font-weight:bold}";

const PANEL: &str = "<div id=\"g-panel\">\
<div id=\"g-indicator\" data-state=\"waiting\">WAITING for the robot</div>\
<table id=\"g-figures\">\
<tr><td>flange move to the goal</td><td class=\"n\" id=\"g-distance\">–</td><td>mm</td>\
<td class=\"n\" id=\"g-rotation\">–</td><td>°</td></tr>\
<tr><td>tool origin to the plan</td><td class=\"n\" id=\"g-tip\">–</td><td>mm</td></tr>\
<tr><td>&nbsp;&nbsp;along the axis (+ to advance)</td><td class=\"n\" id=\"g-along\">–</td>\
<td>mm</td></tr>\
<tr><td>&nbsp;&nbsp;across the axis</td><td class=\"n\" id=\"g-across\">–</td><td>mm</td></tr>\
<tr><td>tool axis to the planned axis</td><td class=\"n\" id=\"g-angle\">–</td><td>°</td></tr>\
<tr><td>predicted error at the target (95 %)</td><td class=\"n\" id=\"g-predicted\">–</td>\
<td>mm</td></tr>\
<tr><td>tolerance</td><td class=\"n\" id=\"g-tolerance\">–</td><td></td></tr>\
<tr><td>goal</td><td colspan=\"4\" id=\"g-reach\">–</td></tr>\
<tr><td>robot time, poses read</td><td class=\"n\" id=\"g-time\">–</td><td>s</td>\
<td class=\"n\" id=\"g-seq\">–</td><td></td></tr>\
</table></div>\n";

const SCRIPT: &str = r#"(function () {
  'use strict';
  var G = window.camregGuide = { last: null, readings: 0, state: 'waiting', detail: '' };
  function put(id, text) { document.getElementById(id).textContent = text; }
  // two decimals, never "-0.00"
  function f2(v) { var t = v.toFixed(2); return t === '-0.00' ? '0.00' : t; }
  function indicate(state, text) {
    var el = document.getElementById('g-indicator');
    el.setAttribute('data-state', state);
    el.textContent = text;
    G.state = state;
  }
  function drawTool(r) {
    var v = window.camregViews && window.camregViews[0];
    if (!v || !v.ready) return;
    var o = r.tool_origin_ct, a = r.tool_axis_ct, back = 100, ahead = CAMREG_GUIDE.ahead, p = [];
    for (var k = 0; k < 3; k++) p.push(o[k] - a[k] * back);
    for (k = 0; k < 3; k++) p.push(o[k]);
    for (k = 0; k < 3; k++) p.push(o[k]);
    for (k = 0; k < 3; k++) p.push(o[k] + a[k] * ahead);
    v.setPositions(CAMREG_GUIDE.tool, p);
    v.setColour(CAMREG_GUIDE.tool, r.in_tolerance ? [20, 160, 60] : [220, 40, 40]);
  }
  function reading(r) {
    G.last = r;
    G.readings++;
    put('g-distance', f2(r.distance_mm));
    put('g-rotation', f2(r.rotation_deg));
    put('g-tip', f2(r.tip_mm));
    var along = f2(r.along_mm);
    put('g-along', (along.charAt(0) === '-' || along === '0.00' ? '' : '+') + along);
    put('g-across', f2(r.across_mm));
    put('g-angle', f2(r.angle_deg));
    put('g-predicted', r.bound95_mm == null ? 'unknown' : f2(r.bound95_mm));
    put('g-tolerance', f2(r.tolerance_mm) + ' mm, ' + f2(r.tolerance_deg) + '°');
    put('g-reach', r.reachable ? 'inside the reach box' : 'OUTSIDE the reach box');
    put('g-time', r.robot_time_s.toFixed(3));
    put('g-seq', String(r.seq));
    if (r.tracking === 'moved' && !r.followed) indicate('moved', 'PATIENT MOVED');
    else if (r.tracking === 'lost') indicate('tracking-lost', 'TRACKING LOST');
    else if (r.in_tolerance) indicate('in', r.followed ? 'IN TOLERANCE (tracked head)' : 'IN TOLERANCE');
    else indicate('out', 'NOT THERE: ' + f2(r.tip_mm) + ' mm, ' + f2(r.angle_deg) + '°');
    drawTool(r);
  }
  function status(m) {
    G.detail = m.detail;
    var words = { waiting: 'WAITING for the robot', stale: 'STALE: no fresh pose', lost: 'LINK LOST',
                  moved: 'PATIENT MOVED', 'tracking-lost': 'TRACKING LOST' };
    indicate(m.state, words[m.state] || m.state);
    if (G.last) drawTool({ tool_origin_ct: G.last.tool_origin_ct, tool_axis_ct: G.last.tool_axis_ct, in_tolerance: false });
  }
  var es = new EventSource('events');
  es.onmessage = function (ev) {
    var m = JSON.parse(ev.data);
    if (m.kind === 'reading') reading(m); else status(m);
    if (m.kind === 'status' && m.state === 'lost') es.close();
  };
  es.onerror = function () {
    if (G.state !== 'lost') status({ state: 'lost', detail: 'the page lost camreg guide' });
  };
})();"#;
