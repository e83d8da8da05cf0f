//! Which colour and depth images make the frames of a folder import, in the layouts people
//! save RGB-D sequences in:
//! - two folders (`color/`, `depth/`, as Open3D and Redwood keep them): frames paired by file
//!   stem (`00003.jpg` with `00003.png`); when no stem matches and both are timestamps (TUM's
//!   `1305031102.175304.png`), by time;
//! - TUM's lists `rgb.txt` and `depth.txt` (`timestamp path` per line): paired by time, each
//!   colour frame with the nearest unused depth frame within 20 ms (TUM's `associate.py`);
//! - an association file: TUM's (`t_rgb rgb/… t_depth depth/…`) or Open3D's `rgbd.match`
//!   (`depth/… color/…`).
//!
//! Paths in a list are relative to the list's folder. A frame's time is known from a TUM list
//! or a timestamp name (a stem of seconds with a fractional part).

use std::path::{Path, PathBuf};

use super::trajectory::seconds_to_ns;
use crate::{Error, Result};

/// One frame: its colour image, its depth image when the import has depth, its time (ns).
#[derive(Debug, Clone, PartialEq)]
pub struct FramePair {
    pub rgb: PathBuf,
    pub depth: Option<PathBuf>,
    pub t_ns: Option<i64>,
}

/// How the frames were laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    Folders,
    TumLists,
    TumAssociations,
    Open3dMatch,
}

impl Layout {
    /// Millimetres per depth count the layout's sources write: TUM's factor 5000 per metre,
    /// Open3D's and most cameras' 1000.
    pub fn depth_unit_mm(self) -> f64 {
        match self {
            Layout::TumLists | Layout::TumAssociations => 0.2,
            Layout::Folders | Layout::Open3dMatch => 1.0,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Layout::Folders => "folders",
            Layout::TumLists => "TUM rgb.txt/depth.txt",
            Layout::TumAssociations => "TUM associations",
            Layout::Open3dMatch => "Open3D rgbd.match",
        }
    }
}

/// The largest time between a colour and a depth frame paired by time (TUM's default).
pub const MAX_PAIR_NS: i64 = 20_000_000;

/// The frames of `images` (a folder, a TUM list or an association file) with the depth of
/// `depth` (a folder or a TUM list; none for an RGB import or an association file). Colour
/// frames that a TUM list leaves without depth are dropped and counted in the second value.
pub fn frames(images: &Path, depth: Option<&Path>) -> Result<(Vec<FramePair>, Layout, usize)> {
    if images.is_dir() {
        let rgb = super::import::list_images(images)?;
        if rgb.is_empty() {
            return Err(Error::invalid(
                images.display().to_string(),
                "no images (.png, .jpg, .jpeg, .bmp) in the folder",
            ));
        }
        let Some(depth) = depth else {
            return Ok((
                rgb.into_iter()
                    .map(|p| FramePair {
                        t_ns: stem_time(&p),
                        rgb: p,
                        depth: None,
                    })
                    .collect(),
                Layout::Folders,
                0,
            ));
        };
        if !depth.is_dir() {
            return Err(Error::invalid(
                depth.display().to_string(),
                "colour frames in a folder need their depth in a folder too",
            ));
        }
        let d = super::import::list_images(depth)?;
        return by_name(images, &rgb, depth, &d).map(|(f, dropped)| (f, Layout::Folders, dropped));
    }
    let lines = list_lines(images)?;
    match lines.first().map(|t| t.tokens.len()) {
        Some(4) => {
            refuse_depth(depth, images)?;
            let f = lines
                .iter()
                .map(|t| {
                    Ok(FramePair {
                        t_ns: Some(parse_time(&t.tokens[0], images, t.line)?),
                        rgb: rel(images, &t.tokens[1]),
                        depth: Some(rel(images, &t.tokens[3])),
                    })
                })
                .collect::<Result<_>>()?;
            Ok((f, Layout::TumAssociations, 0))
        }
        Some(2) if lines[0].tokens[0].parse::<f64>().is_err() => {
            refuse_depth(depth, images)?;
            let f = lines
                .iter()
                .map(|t| FramePair {
                    rgb: rel(images, &t.tokens[1]),
                    depth: Some(rel(images, &t.tokens[0])),
                    t_ns: None,
                })
                .collect();
            Ok((f, Layout::Open3dMatch, 0))
        }
        Some(2) => {
            let rgb = timed_list(images, &lines)?;
            let Some(depth) = depth else {
                let f = rgb
                    .into_iter()
                    .map(|(t, p)| FramePair {
                        rgb: p,
                        depth: None,
                        t_ns: Some(t),
                    })
                    .collect();
                return Ok((f, Layout::TumLists, 0));
            };
            if depth.is_dir() {
                return Err(Error::invalid(
                    depth.display().to_string(),
                    "colour frames from a TUM list need their depth from a list too (depth.txt)",
                ));
            }
            let d = timed_list(depth, &list_lines(depth)?)?;
            let (f, dropped) = by_time(&rgb, &d);
            if f.is_empty() {
                return Err(Error::invalid(
                    images.display().to_string(),
                    format!(
                        "no colour frame has a depth frame of {} within {} ms",
                        depth.display(),
                        MAX_PAIR_NS / 1_000_000
                    ),
                ));
            }
            Ok((f, Layout::TumLists, dropped))
        }
        _ => Err(Error::format(
            images,
            "not a frame list: expected `timestamp path` (TUM rgb.txt), `t rgb t depth` (TUM associations) or `depth color` (Open3D rgbd.match) per line",
        )),
    }
}

fn refuse_depth(depth: Option<&Path>, list: &Path) -> Result<()> {
    match depth {
        None => Ok(()),
        Some(d) => Err(Error::invalid(
            d.display().to_string(),
            format!(
                "{} already pairs every colour frame with its depth",
                list.display()
            ),
        )),
    }
}

/// A path of a list, relative to the list's folder.
fn rel(list: &Path, p: &str) -> PathBuf {
    list.parent().unwrap_or(Path::new(".")).join(p)
}

struct Tokens {
    line: usize,
    tokens: Vec<String>,
}

/// The data lines of a list (`#` comments and blank lines skipped), all of one width.
fn list_lines(path: &Path) -> Result<Vec<Tokens>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let lines: Vec<Tokens> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|(i, l)| Tokens {
            line: i + 1,
            tokens: l.split_whitespace().map(str::to_string).collect(),
        })
        .collect();
    let width = lines.first().map_or(0, |t| t.tokens.len());
    if let Some(t) = lines.iter().find(|t| t.tokens.len() != width) {
        return Err(Error::format(
            path,
            format!(
                "line {}: {} fields where the list has {width}",
                t.line,
                t.tokens.len()
            ),
        ));
    }
    if lines.is_empty() {
        return Err(Error::format(path, "no frames listed"));
    }
    Ok(lines)
}

fn parse_time(t: &str, path: &Path, line: usize) -> Result<i64> {
    let s = t
        .parse::<f64>()
        .map_err(|_| Error::format(path, format!("line {line}: `{t}` is not a timestamp")))?;
    seconds_to_ns(s, path, line)
}

fn timed_list(path: &Path, lines: &[Tokens]) -> Result<Vec<(i64, PathBuf)>> {
    lines
        .iter()
        .map(|t| {
            if t.tokens.len() != 2 {
                return Err(Error::format(
                    path,
                    format!("line {}: expected `timestamp path`", t.line),
                ));
            }
            Ok((
                parse_time(&t.tokens[0], path, t.line)?,
                rel(path, &t.tokens[1]),
            ))
        })
        .collect()
}

/// A timestamp name (`1305031102.175304.png`): seconds with a fractional part.
fn stem_time(p: &Path) -> Option<i64> {
    let stem = p.file_stem()?.to_str()?;
    if !stem.contains('.') {
        return None;
    }
    seconds_to_ns(stem.parse().ok()?, p, 0).ok()
}

/// Colour and depth folders paired by stem; when no stem matches and both are timestamps, by
/// time. A colour frame without depth (or a depth frame without colour) by name is an error.
fn by_name(
    rgb_dir: &Path,
    rgb: &[PathBuf],
    depth_dir: &Path,
    depth: &[PathBuf],
) -> Result<(Vec<FramePair>, usize)> {
    let stem = |p: &Path| p.file_stem().map(|s| s.to_os_string());
    let by_stem: std::collections::HashMap<_, &PathBuf> =
        depth.iter().filter_map(|d| Some((stem(d)?, d))).collect();
    let matched = rgb
        .iter()
        .filter(|r| stem(r).is_some_and(|s| by_stem.contains_key(&s)))
        .count();
    if matched == 0 {
        let times = |v: &[PathBuf]| -> Option<Vec<(i64, PathBuf)>> {
            v.iter().map(|p| Some((stem_time(p)?, p.clone()))).collect()
        };
        if let (Some(r), Some(d)) = (times(rgb), times(depth)) {
            let (f, dropped) = by_time(&r, &d);
            if !f.is_empty() {
                return Ok((f, dropped));
            }
        }
    }
    if let Some(r) = rgb
        .iter()
        .find(|r| !stem(r).is_some_and(|s| by_stem.contains_key(&s)))
    {
        return Err(Error::invalid(
            r.display().to_string(),
            format!(
                "has no depth image of the same name in {} ({} colour, {} depth images)",
                depth_dir.display(),
                rgb.len(),
                depth.len()
            ),
        ));
    }
    if depth.len() != rgb.len() {
        let names: std::collections::HashSet<_> = rgb.iter().filter_map(|r| stem(r)).collect();
        if let Some(d) = depth
            .iter()
            .find(|d| !stem(d).is_some_and(|s| names.contains(&s)))
        {
            return Err(Error::invalid(
                d.display().to_string(),
                format!(
                    "has no colour image of the same name in {}",
                    rgb_dir.display()
                ),
            ));
        }
    }
    Ok((
        rgb.iter()
            .filter_map(|r| {
                let d = by_stem.get(&stem(r)?)?;
                Some(FramePair {
                    t_ns: stem_time(r),
                    rgb: r.clone(),
                    depth: Some((*d).clone()),
                })
            })
            .collect(),
        0,
    ))
}

/// TUM's association: every (colour, depth) pair within [`MAX_PAIR_NS`], taken closest first,
/// each frame used once; the pairs in colour order and the colour frames left without depth.
fn by_time(rgb: &[(i64, PathBuf)], depth: &[(i64, PathBuf)]) -> (Vec<FramePair>, usize) {
    let mut depth_sorted: Vec<(usize, i64)> = depth.iter().map(|(t, _)| *t).enumerate().collect();
    depth_sorted.sort_by_key(|&(_, t)| t);
    let mut cands: Vec<(i64, usize, usize)> = Vec::new();
    for (i, (t, _)) in rgb.iter().enumerate() {
        let lo = depth_sorted.partition_point(|&(_, d)| d < t - MAX_PAIR_NS);
        for &(j, d) in depth_sorted[lo..]
            .iter()
            .take_while(|&&(_, d)| d <= t + MAX_PAIR_NS)
        {
            cands.push(((d - t).abs(), i, j));
        }
    }
    cands.sort_unstable();
    let (mut rgb_used, mut depth_used) = (vec![None; rgb.len()], vec![false; depth.len()]);
    for (_, i, j) in cands {
        if rgb_used[i].is_none() && !depth_used[j] {
            rgb_used[i] = Some(j);
            depth_used[j] = true;
        }
    }
    let pairs: Vec<FramePair> = rgb_used
        .iter()
        .enumerate()
        .filter_map(|(i, j)| {
            j.map(|j| FramePair {
                rgb: rgb[i].1.clone(),
                depth: Some(depth[j].1.clone()),
                t_ns: Some(rgb[i].0),
            })
        })
        .collect();
    let dropped = rgb.len() - pairs.len();
    (pairs, dropped)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(dir: &Path, names: &[&str]) {
        std::fs::create_dir_all(dir).unwrap();
        for n in names {
            std::fs::write(dir.join(n), b"").unwrap();
        }
    }

    #[test]
    fn folders_pair_by_name_and_refuse_a_missing_frame() {
        let d = tempfile::tempdir().unwrap();
        let (c, z) = (d.path().join("color"), d.path().join("depth"));
        touch(&c, &["00000.jpg", "00001.jpg"]);
        touch(&z, &["00000.png", "00001.png"]);
        let (f, layout, dropped) = frames(&c, Some(&z)).unwrap();
        assert_eq!((layout, dropped, f.len()), (Layout::Folders, 0, 2));
        assert_eq!(f[1].depth.as_deref(), Some(z.join("00001.png").as_path()));
        assert_eq!(f[1].t_ns, None);
        std::fs::remove_file(z.join("00001.png")).unwrap();
        let e = frames(&c, Some(&z)).unwrap_err().to_string();
        assert!(
            e.contains("00001.jpg") && e.contains("no depth image"),
            "{e}"
        );
        touch(&z, &["00001.png", "00002.png"]);
        let e = frames(&c, Some(&z)).unwrap_err().to_string();
        assert!(
            e.contains("00002.png") && e.contains("no colour image"),
            "{e}"
        );
    }

    #[test]
    fn tum_lists_and_timestamp_names_pair_by_time() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path();
        std::fs::write(
            p.join("rgb.txt"),
            "# color images\n1.000 rgb/1.000.png\n1.033 rgb/1.033.png\n1.066 rgb/1.066.png\n",
        )
        .unwrap();
        // the second depth frame is closer to the first colour frame than the first is: the
        // closest pairs go first, each frame once; the last colour frame has none within 20 ms
        std::fs::write(
            p.join("depth.txt"),
            "0.985 depth/a.png\n1.004 depth/b.png\n1.030 depth/c.png\n",
        )
        .unwrap();
        let (f, layout, dropped) = frames(&p.join("rgb.txt"), Some(&p.join("depth.txt"))).unwrap();
        assert_eq!((layout, dropped), (Layout::TumLists, 1));
        assert_eq!(f.len(), 2);
        assert_eq!(f[0].depth.as_deref(), Some(p.join("depth/b.png").as_path()));
        assert_eq!(f[1].depth.as_deref(), Some(p.join("depth/c.png").as_path()));
        assert_eq!(f[0].t_ns, Some(1_000_000_000));
        assert_eq!(layout.depth_unit_mm(), 0.2);
        // timestamp-named folders
        let (c, z) = (p.join("c"), p.join("z"));
        touch(&c, &["1305031102.175304.png", "1305031102.211214.png"]);
        touch(&z, &["1305031102.160407.png", "1305031102.226738.png"]);
        let (f, _, dropped) = frames(&c, Some(&z)).unwrap();
        assert_eq!((f.len(), dropped), (2, 0));
        assert!(f[0]
            .depth
            .as_ref()
            .unwrap()
            .ends_with("1305031102.160407.png"));
    }

    #[test]
    fn association_files_of_tum_and_open3d() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path();
        std::fs::write(
            p.join("rgbd.match"),
            "depth/00000.png color/00000.jpg\ndepth/00001.png color/00001.jpg\n",
        )
        .unwrap();
        let (f, layout, _) = frames(&p.join("rgbd.match"), None).unwrap();
        assert_eq!(layout, Layout::Open3dMatch);
        assert_eq!(f[1].rgb, p.join("color/00001.jpg"));
        assert_eq!(
            f[1].depth.as_deref(),
            Some(p.join("depth/00001.png").as_path())
        );
        std::fs::write(p.join("assoc.txt"), "1.0 rgb/a.png 1.01 depth/a.png\n").unwrap();
        let (f, layout, _) = frames(&p.join("assoc.txt"), None).unwrap();
        assert_eq!(layout, Layout::TumAssociations);
        assert_eq!(f[0].t_ns, Some(1_000_000_000));
        let e = frames(&p.join("assoc.txt"), Some(p))
            .unwrap_err()
            .to_string();
        assert!(e.contains("already pairs"), "{e}");
        std::fs::write(p.join("bad.txt"), "1.0 rgb/a.png 1.01\n").unwrap();
        let e = frames(&p.join("bad.txt"), None).unwrap_err().to_string();
        assert!(
            e.contains("bad.txt") && e.contains("not a frame list"),
            "{e}"
        );
    }
}
