//! Reports a person can look at: one self-contained HTML page (pictures embedded as PNG data,
//! plots as inline SVG drawn with plotters, numbers as tables, and interactive 3D views drawn by
//! the one embedded script, [`crate::view`]'s viewer), with nothing fetched from elsewhere, so it
//! opens from a USB stick in the theatre. The pictures stay for print.

use std::path::{Path, PathBuf};

use base64::Engine;
use plotters::prelude::*;

use crate::{Error, Result};

/// A block of the page, in order.
#[derive(Debug, Clone)]
pub enum Block {
    Heading(String),
    Text(String),
    /// A verdict line, coloured by whether it is `ok`.
    Verdict(String),
    Table {
        header: Vec<String>,
        rows: Vec<Vec<String>>,
    },
    Image {
        caption: String,
        png: Vec<u8>,
    },
    Svg {
        caption: String,
        svg: String,
    },
    /// An interactive 3D view, already rendered by [`crate::view::page::fragment`].
    View(String),
}

/// An HTML report under construction.
#[derive(Debug, Clone)]
pub struct Report {
    pub title: String,
    pub blocks: Vec<Block>,
    /// Clouds written beside the page (file name, cloud): the full clouds its views thin out.
    pub attachments: Vec<(String, crate::cloud::PointCloud)>,
}

impl Report {
    pub fn new(title: impl Into<String>) -> Report {
        Report {
            title: title.into(),
            blocks: Vec::new(),
            attachments: Vec::new(),
        }
    }

    pub fn heading(&mut self, s: impl Into<String>) -> &mut Self {
        self.blocks.push(Block::Heading(s.into()));
        self
    }

    pub fn text(&mut self, s: impl Into<String>) -> &mut Self {
        self.blocks.push(Block::Text(s.into()));
        self
    }

    pub fn verdict(&mut self, s: impl Into<String>) -> &mut Self {
        self.blocks.push(Block::Verdict(s.into()));
        self
    }

    pub fn table(&mut self, header: &[&str], rows: Vec<Vec<String>>) -> &mut Self {
        self.blocks.push(Block::Table {
            header: header.iter().map(|h| h.to_string()).collect(),
            rows,
        });
        self
    }

    pub fn image(&mut self, caption: impl Into<String>, png: Vec<u8>) -> &mut Self {
        self.blocks.push(Block::Image {
            caption: caption.into(),
            png,
        });
        self
    }

    pub fn svg(&mut self, caption: impl Into<String>, svg: String) -> &mut Self {
        self.blocks.push(Block::Svg {
            caption: caption.into(),
            svg,
        });
        self
    }

    /// An interactive 3D view of `scene`.
    pub fn view(
        &mut self,
        caption: &str,
        scene: &crate::view::Scene,
        opts: &crate::view::page::PageOptions,
    ) -> Result<&mut Self> {
        let html = crate::view::page::fragment(scene, caption, opts)?;
        self.blocks.push(Block::View(html));
        Ok(self)
    }

    /// True when the page holds an interactive view.
    pub fn has_view(&self) -> bool {
        self.blocks.iter().any(|b| matches!(b, Block::View(_)))
    }

    /// The page.
    pub fn html(&self) -> String {
        let mut h = String::new();
        h.push_str("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n");
        h.push_str(&format!("<title>{}</title>\n", escape(&self.title)));
        h.push_str(
            "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}\
             table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;\
             text-align:right}th{background:#eee}figure{display:inline-block;margin:0.5em}\
             figcaption{font-size:90%;color:#555}.ok{color:#060;font-weight:bold}\
             .bad{color:#a00;font-weight:bold}</style>\n</head><body>\n",
        );
        h.push_str(&format!("<h1>{}</h1>\n", escape(&self.title)));
        for b in &self.blocks {
            match b {
                Block::Heading(s) => h.push_str(&format!("<h2>{}</h2>\n", escape(s))),
                Block::Text(s) => h.push_str(&format!("<p>{}</p>\n", escape(s))),
                Block::Verdict(s) => {
                    let class = if s == "ok" { "ok" } else { "bad" };
                    h.push_str(&format!(
                        "<p>verdict: <span class=\"{class}\">{}</span></p>\n",
                        escape(s)
                    ));
                }
                Block::Table { header, rows } => {
                    h.push_str("<table><tr>");
                    for c in header {
                        h.push_str(&format!("<th>{}</th>", escape(c)));
                    }
                    h.push_str("</tr>\n");
                    for r in rows {
                        h.push_str("<tr>");
                        for c in r {
                            h.push_str(&format!("<td>{}</td>", escape(c)));
                        }
                        h.push_str("</tr>\n");
                    }
                    h.push_str("</table>\n");
                }
                Block::Image { caption, png } => {
                    let data = base64::engine::general_purpose::STANDARD.encode(png);
                    h.push_str(&format!(
                        "<figure><img alt=\"{0}\" src=\"data:image/png;base64,{data}\"><figcaption>{0}</figcaption></figure>\n",
                        escape(caption)
                    ));
                }
                Block::Svg { caption, svg } => {
                    h.push_str(&format!(
                        "<figure>{svg}<figcaption>{}</figcaption></figure>\n",
                        escape(caption)
                    ));
                }
                Block::View(html) => h.push_str(html),
            }
        }
        if self.has_view() {
            h.push_str(&crate::view::page::viewer_script());
        }
        h.push_str(&format!(
            "<p><small>camreg {}</small></p>\n</body></html>\n",
            env!("CARGO_PKG_VERSION")
        ));
        h
    }

    /// Writes `dir/index.html` and the attached clouds, all or none (refusing to replace any
    /// unless `force`); returns the page's path.
    pub fn write(&self, dir: &Path, force: bool) -> Result<PathBuf> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let path = dir.join("index.html");
        let html = self.html();
        crate::io::all_or_nothing(|| {
            for (name, cloud) in &self.attachments {
                crate::io::write_cloud(
                    &dir.join(name),
                    cloud,
                    crate::io::WriteOptions {
                        ascii: false,
                        force,
                    },
                )?;
            }
            crate::io::atomic_write(&path, force, |w| {
                w.write_all(html.as_bytes())
                    .map_err(|e| Error::io("<output>", e))
            })
        })?;
        Ok(path)
    }
}

use crate::view::page::escape;

fn plot_error(e: impl std::fmt::Display) -> Error {
    Error::invalid("plot", e.to_string())
}

/// A histogram of `values` (e.g. signed residuals, mm) as SVG.
pub fn histogram_svg(values: &[f64], bins: usize, x_label: &str) -> Result<String> {
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() || bins == 0 {
        return Err(Error::invalid("histogram", "no finite values"));
    }
    let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5, hi + 0.5)
    };
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    for v in &finite {
        counts[(((v - lo) / w) as usize).min(bins - 1)] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1) as f64 * 1.1;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (520, 300)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(lo..hi, 0.0..top)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc("points")
            .draw()
            .map_err(plot_error)?;
        chart
            .draw_series(counts.iter().enumerate().map(|(i, &c)| {
                let x0 = lo + i as f64 * w;
                Rectangle::new([(x0, 0.0), (x0 + w, c as f64)], BLUE.mix(0.6).filled())
            }))
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// Bars, one per label, grouped by series (e.g. coarse and fine TRE per position), as SVG.
pub fn bars_svg(labels: &[String], series: &[(&str, Vec<f64>)], y_label: &str) -> Result<String> {
    bar_chart(labels, series, &[], false, y_label)
}

/// Box plots (min, q1, median, q3, max) per label, as SVG.
pub fn boxplot_svg(labels: &[String], boxes: &[super::Quartiles], y_label: &str) -> Result<String> {
    if labels.is_empty() || labels.len() != boxes.len() {
        return Err(Error::invalid("box plot", "one box per label needed"));
    }
    let top = boxes
        .iter()
        .map(|q| q.max)
        .fold(0.0_f64, f64::max)
        .max(1e-6)
        * 1.15;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (620, 320)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(labels.into_segmented(), 0.0f32..top as f32)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_desc(y_label)
            .draw()
            .map_err(plot_error)?;
        chart
            .draw_series(labels.iter().zip(boxes).map(|(l, q)| {
                let quart = plotters::data::Quartiles::new(&[
                    q.min as f32,
                    q.q1 as f32,
                    q.median as f32,
                    q.q3 as f32,
                    q.max as f32,
                ]);
                Boxplot::new_vertical(SegmentValue::CenterOf(l), &quart)
                    .width(30)
                    .style(BLUE)
            }))
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// Lines through `(x, y)` points, one per series, as SVG.
pub fn lines_svg(
    series: &[(&str, Vec<(f64, f64)>)],
    x_label: &str,
    y_label: &str,
) -> Result<String> {
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    if pts.is_empty() {
        return Err(Error::invalid("line plot", "no finite points"));
    }
    let (x0, x1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
        (a.0.min(p.0), a.1.max(p.0))
    });
    let y1 = pts.iter().map(|p| p.1).fold(0.0_f64, f64::max).max(1e-6) * 1.15;
    let (x0, x1) = if x1 > x0 {
        (x0, x1)
    } else {
        (x0 - 1.0, x1 + 1.0)
    };
    let colours = [
        RGBColor(70, 110, 190),
        RGBColor(220, 120, 40),
        RGBColor(60, 150, 80),
    ];
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (520, 300)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, 0.0..y1)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()
            .map_err(plot_error)?;
        for (s, (name, v)) in series.iter().enumerate() {
            let c = colours[s % colours.len()];
            chart
                .draw_series(LineSeries::new(v.iter().copied(), c.stroke_width(2)))
                .map_err(plot_error)?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 14, y)], c.stroke_width(2))
                });
            chart
                .draw_series(v.iter().map(|&p| Circle::new(p, 3, c.filled())))
                .map_err(plot_error)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// A scatter plot of `(x, y)` on log–log axes with the diagonal `y = x` (predicted against
/// true errors span decades).
pub fn scatter_svg(points: &[(f64, f64)], x_label: &str, y_label: &str) -> Result<String> {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite() && *x > 0.0 && *y > 0.0)
        .collect();
    if pts.is_empty() {
        return Err(Error::invalid("scatter plot", "no positive finite points"));
    }
    let lo = pts
        .iter()
        .map(|p| p.0.min(p.1))
        .fold(f64::INFINITY, f64::min)
        * 0.8;
    let hi = pts.iter().map(|p| p.0.max(p.1)).fold(0.0, f64::max) * 1.25;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (520, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d((lo..hi).log_scale(), (lo..hi).log_scale())
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()
            .map_err(plot_error)?;
        chart
            .draw_series(LineSeries::new(vec![(lo, lo), (hi, hi)], BLACK.mix(0.5)))
            .map_err(plot_error)?;
        let c = RGBColor(70, 110, 190);
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 2, c.mix(0.6).filled())))
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

/// Stacked bars, one per label (e.g. a target's predicted error split by source), with an
/// optional marker per label for each of `marks` (e.g. the 95 % bound, the true error), as SVG.
pub fn stacked_bars_svg(
    labels: &[String],
    series: &[(&str, Vec<f64>)],
    marks: &[(&str, Vec<f64>)],
    y_label: &str,
) -> Result<String> {
    bar_chart(labels, series, marks, true, y_label)
}

/// Bars per label, the series side by side or `stacked`, with a horizontal marker per label
/// for each of `marks`.
fn bar_chart(
    labels: &[String],
    series: &[(&str, Vec<f64>)],
    marks: &[(&str, Vec<f64>)],
    stacked: bool,
    y_label: &str,
) -> Result<String> {
    if labels.is_empty() || series.is_empty() {
        return Err(Error::invalid("bar chart", "nothing to draw"));
    }
    let n = labels.len();
    let value = |v: &[f64], i: usize| v.get(i).copied().filter(|x| x.is_finite());
    let tallest = (0..n)
        .map(|i| {
            let vals = series.iter().filter_map(|(_, v)| value(v, i));
            if stacked {
                vals.sum()
            } else {
                vals.fold(0.0, f64::max)
            }
        })
        .chain(marks.iter().flat_map(|(_, v)| v.iter().copied()))
        .filter(|v| v.is_finite())
        .fold(0.0_f64, f64::max)
        .max(1e-6);
    // room above for the legend
    let top = tallest
        * if stacked || !marks.is_empty() {
            1.6
        } else {
            1.15
        };
    let colours = if stacked {
        vec![
            RGBColor(150, 150, 150),
            RGBColor(70, 110, 190),
            RGBColor(220, 120, 40),
            RGBColor(60, 150, 80),
            RGBColor(170, 80, 160),
        ]
    } else {
        vec![
            RGBColor(70, 110, 190),
            RGBColor(220, 120, 40),
            RGBColor(60, 150, 80),
        ]
    };
    let mark_colours = [RGBColor(200, 30, 30), BLACK];
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 340)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(60)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..n as f64, 0.0..top)
            .map_err(plot_error)?;
        let names = labels.to_vec();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n)
            .x_label_formatter(&|x| names.get(x.floor() as usize).cloned().unwrap_or_default())
            .y_desc(y_label)
            .draw()
            .map_err(plot_error)?;
        let k = series.len() as f64;
        let mut base = vec![0.0; n];
        for (s, (name, values)) in series.iter().enumerate() {
            let c = colours[s % colours.len()];
            let bars: Vec<Rectangle<(f64, f64)>> = (0..n)
                .filter_map(|i| {
                    let v = value(values, i)?;
                    let (x0, x1, y0) = if stacked {
                        (i as f64 + 0.2, i as f64 + 0.8, base[i])
                    } else {
                        let x0 = i as f64 + 0.1 + 0.8 * s as f64 / k;
                        (x0, x0 + 0.8 / k, 0.0)
                    };
                    base[i] += v;
                    Some(Rectangle::new([(x0, y0), (x1, y0 + v)], c.filled()))
                })
                .collect();
            chart
                .draw_series(bars)
                .map_err(plot_error)?
                .label(*name)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], c.filled()));
        }
        for (m, (name, values)) in marks.iter().enumerate() {
            let c = mark_colours[m % mark_colours.len()];
            chart
                .draw_series((0..n).filter_map(|i| {
                    let v = value(values, i)?;
                    Some(PathElement::new(
                        vec![(i as f64 + 0.1, v), (i as f64 + 0.9, v)],
                        c.stroke_width(3),
                    ))
                }))
                .map_err(plot_error)?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 14, y)], c.stroke_width(3))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_escapes_text_and_embeds_pictures_and_plots() {
        let mut r = Report::new("a <test> & more");
        r.heading("numbers")
            .verdict("ok")
            .table(&["a", "b"], vec![vec!["1".into(), "<2>".into()]])
            .image("pic", vec![1, 2, 3])
            .svg(
                "plot",
                histogram_svg(&[0.1, 0.2, 0.2, -0.3], 4, "mm").unwrap(),
            );
        let h = r.html();
        assert!(h.contains("<title>a &lt;test&gt; &amp; more</title>"));
        assert!(h.contains("<td>&lt;2&gt;</td>"));
        assert!(h.contains("data:image/png;base64,AQID"));
        assert!(h.contains("<svg") && h.contains("class=\"ok\""));
        // nothing runs and nothing is fetched
        assert!(!h.contains("<script") && !h.contains("src=\"http") && !h.contains("href=\"http"));
        let dir = tempfile::tempdir().unwrap();
        let path = r.write(dir.path(), false).unwrap();
        assert!(r.write(dir.path(), false).is_err());
        assert_eq!(std::fs::read_to_string(path).unwrap(), h);
        assert!(histogram_svg(&[], 4, "mm").is_err());
        let q = super::super::Quartiles::of(&[1.0, 2.0, 3.0]).unwrap();
        assert!(boxplot_svg(&["x".into()], &[q], "mm")
            .unwrap()
            .contains("<svg"));
        assert!(bars_svg(&["a".into()], &[("s", vec![1.0])], "mm")
            .unwrap()
            .contains("<svg"));
        assert!(lines_svg(&[("s", vec![(1.0, 1.0), (2.0, 3.0)])], "x", "y")
            .unwrap()
            .contains("<svg"));
    }
}
