//! Reports of a classifier's test results: plots, tables and a self-contained HTML page
//! (ALGORITHMS.md §9; Tao & Zhou 2017 Table 4 and Figs. 8–10).
//!
//! The module takes plain data and does no model I/O: predictions and per-class scores of a
//! model on a test set ([`ScoredSet`]), optional comparison sets (other descriptors, like the
//! paper's Fig. 9; other classifiers, like Fig. 10) and an optional classified scene with its
//! fitted fruits ([`SceneView`], like Fig. 8). [`write_report`] computes every metric with
//! [`crate::metrics`] and writes, into one folder:
//!
//! - `report.html`: one file, every figure inlined as SVG, no network access needed;
//! - `report.md`: the same tables, linking the PNG figures;
//! - `metrics.json`, `per_class.csv`, `confusion.csv`, `pr_curves.csv`;
//! - `pr_classes`, `pr_descriptors`, `pr_classifiers`, `confusion`, `scene` as `.svg` and `.png`
//!   (the comparison and scene figures only when their data is given).
//!
//! Plots are drawn with plotters and the DejaVu font compiled into the binary, so nothing
//! depends on system fonts. Output is a pure function of the input: the same data gives
//! byte-identical files. Every file is written atomically.

pub mod evaluation;
pub mod figure;
pub mod font;
pub mod heatmap;
pub mod html;
pub mod pr_plot;
pub mod scene;
pub mod tables;

pub use evaluation::{ClassRanking, ScoredSet, SetMetrics, evaluate_set};
pub use figure::{Drawable, Figure, render};
pub use heatmap::HeatMap;
pub use pr_plot::{Curve, PrFigure, PrPanel};
pub use scene::{FruitOutline, SceneView, render_scene};

use serde_json::json;
use std::path::{Path, PathBuf};

use crate::atomic::write_bytes_atomic;
use crate::error::{Error, Result};
use crate::metrics::Rounding;
use html::Block;

/// Everything a report shows, as plain data.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReportData {
    /// Page title.
    pub title: String,
    /// Class names in index order (e.g. apple, branch, leaf).
    pub classes: Vec<String>,
    /// Key/value lines saying where the numbers come from (model, dataset, seed, split).
    pub provenance: Vec<(String, String)>,
    /// The model under report, on the test set.
    pub main: ScoredSet,
    /// The same test set under other descriptors (Fig. 9); may be empty.
    pub descriptors: Vec<ScoredSet>,
    /// The same test set under other classifiers (Fig. 10); may be empty.
    pub classifiers: Vec<ScoredSet>,
    /// A classified test scene to picture (Fig. 8).
    pub scene: Option<SceneView>,
    /// How percentages are cut to 2 decimals (half-even by default; the paper truncates).
    pub rounding: Rounding,
}

/// What [`write_report`] computed and wrote.
#[derive(Debug, Clone)]
pub struct ReportOutput {
    /// Metrics of the main set.
    pub main: SetMetrics,
    /// Metrics of the descriptor comparison sets.
    pub descriptors: Vec<SetMetrics>,
    /// Metrics of the classifier comparison sets.
    pub classifiers: Vec<SetMetrics>,
    /// Every file written, in the order written.
    pub files: Vec<PathBuf>,
}

/// One panel per class, one curve per set, with the AP in the legend.
pub fn comparison_figure(caption: &str, sets: &[SetMetrics], classes: &[String]) -> PrFigure {
    let panels = classes
        .iter()
        .enumerate()
        .map(|(c, name)| PrPanel {
            title: name.clone(),
            curves: sets
                .iter()
                .filter_map(|m| {
                    let r = &m.ranking[c];
                    r.average_precision
                        .map(|ap| Curve::from_pr(format!("{} (AP {ap:.3})", m.name), &r.curve))
                })
                .collect(),
        })
        .collect();
    PrFigure {
        caption: caption.to_string(),
        panels,
    }
}

/// One panel with one curve per class of a single set.
pub fn classes_figure(caption: &str, m: &SetMetrics, classes: &[String]) -> PrFigure {
    let curves = classes
        .iter()
        .zip(&m.ranking)
        .filter_map(|(name, r)| {
            r.average_precision
                .map(|ap| Curve::from_pr(format!("{name} (AP {ap:.3})"), &r.curve))
        })
        .collect();
    PrFigure {
        caption: caption.to_string(),
        panels: vec![PrPanel {
            title: m.name.clone(),
            curves,
        }],
    }
}

fn write_figure(dir: &Path, fig: &Figure, files: &mut Vec<PathBuf>) -> Result<()> {
    let svg = dir.join(format!("{}.svg", fig.name));
    write_bytes_atomic(&svg, fig.svg.as_bytes())?;
    files.push(svg);
    let png = dir.join(format!("{}.png", fig.name));
    write_bytes_atomic(&png, &fig.png)?;
    files.push(png);
    Ok(())
}

fn write_text(dir: &Path, name: &str, text: &str, files: &mut Vec<PathBuf>) -> Result<()> {
    let path = dir.join(name);
    write_bytes_atomic(&path, text.as_bytes())?;
    files.push(path);
    Ok(())
}

/// Computes the metrics of `data` and writes the report folder `dir` (created if missing).
/// Errors: inconsistent input (naming the set), or a file that cannot be written (naming it).
pub fn write_report(dir: &Path, data: &ReportData) -> Result<ReportOutput> {
    let k = data.classes.len();
    if k < 2 {
        return Err(Error::InvalidInput(format!(
            "a report needs at least 2 classes, got {k}"
        )));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let main = evaluate_set(&data.main, k)?;
    let descriptors = data
        .descriptors
        .iter()
        .map(|s| evaluate_set(s, k))
        .collect::<Result<Vec<_>>>()?;
    let classifiers = data
        .classifiers
        .iter()
        .map(|s| evaluate_set(s, k))
        .collect::<Result<Vec<_>>>()?;
    let classes = &data.classes;
    let rounding = data.rounding;
    let mut files = Vec::new();

    // Figures.
    let pr_main = classes_figure("Precision–recall per class", &main, classes);
    let (w, h) = pr_main.size();
    let fig_pr = render("pr_classes", w.max(560), h, &pr_main)?;
    let heat = HeatMap {
        caption: format!("Confusion matrix — {}", main.name),
        labels: classes.clone(),
        counts: main.confusion.rows(),
    };
    let (w, h) = heat.size();
    let fig_heat = render("confusion", w, h, &heat)?;
    let fig_desc = if descriptors.is_empty() {
        None
    } else {
        let f = comparison_figure("Precision–recall by descriptor", &descriptors, classes);
        let (w, h) = f.size();
        Some(render("pr_descriptors", w, h, &f)?)
    };
    let fig_clf = if classifiers.is_empty() {
        None
    } else {
        let f = comparison_figure("Precision–recall by classifier", &classifiers, classes);
        let (w, h) = f.size();
        Some(render("pr_classifiers", w, h, &f)?)
    };
    let fig_scene = match &data.scene {
        Some(v) => Some(render_scene("scene", v, 900)?),
        None => None,
    };
    for f in [
        Some(&fig_pr),
        Some(&fig_heat),
        fig_desc.as_ref(),
        fig_clf.as_ref(),
    ]
    .into_iter()
    .flatten()
    .chain(fig_scene.as_ref())
    {
        write_figure(dir, f, &mut files)?;
    }

    // Tables.
    let groups: Vec<(&str, &[SetMetrics])> = vec![
        ("main", std::slice::from_ref(&main)),
        ("descriptor", &descriptors),
        ("classifier", &classifiers),
    ];
    write_text(
        dir,
        "per_class.csv",
        &tables::per_class_csv(&groups, classes),
        &mut files,
    )?;
    write_text(
        dir,
        "confusion.csv",
        &tables::confusion_csv(&main, classes),
        &mut files,
    )?;
    write_text(
        dir,
        "pr_curves.csv",
        &tables::pr_curves_csv(&groups, classes),
        &mut files,
    )?;
    let provenance: serde_json::Map<String, serde_json::Value> = data
        .provenance
        .iter()
        .map(|(k, v)| (k.clone(), serde_json::Value::String(v.clone())))
        .collect();
    let json = json!({
        "title": data.title,
        "classes": classes,
        "provenance": provenance,
        "main": tables::set_json(&main, classes),
        "descriptors": descriptors.iter().map(|m| tables::set_json(m, classes)).collect::<Vec<_>>(),
        "classifiers": classifiers.iter().map(|m| tables::set_json(m, classes)).collect::<Vec<_>>(),
    });
    let mut json_text = serde_json::to_string_pretty(&json)
        .map_err(|e| Error::InvalidInput(format!("serialising metrics.json: {e}")))?;
    json_text.push('\n');
    write_text(dir, "metrics.json", &json_text, &mut files)?;

    // Markdown and HTML share the same sections.
    let provenance_md = {
        let mut s = String::from("| | |\n|---|---|\n");
        for (k, v) in &data.provenance {
            s.push_str(&format!("| {k} | {v} |\n"));
        }
        s
    };
    let rounding_note = match rounding {
        Rounding::HalfEven => "Percentages are rounded half-even to 2 decimals",
        Rounding::Truncate => "Percentages are truncated to 2 decimals, as the paper prints them",
    };
    let main_note = format!(
        "{} test samples. Recall = TP/(TP+FN), precision = TP/(TP+FP), one-vs-rest accuracy = \
         (TP+TN)/n (the paper's Eq. 4; it is not the overall accuracy and is inflated for rare \
         classes). AP is scikit-learn's average_precision_score, PR-AUC the trapezoid \
         auc(recall, precision). {rounding_note}; the exact fraction follows each percentage.",
        main.report.n
    );
    let per_class = tables::per_class_markdown(&main, classes, rounding);
    let confusion = tables::confusion_markdown(&main, classes);
    let desc_table = tables::comparison_markdown(&descriptors, classes, rounding);
    let clf_table = tables::comparison_markdown(&classifiers, classes, rounding);

    let mut md = format!("# {}\n\n", data.title);
    if !data.provenance.is_empty() {
        md.push_str(&provenance_md);
        md.push('\n');
    }
    md.push_str(&format!(
        "## {} on the test set\n\n{main_note}\n\n{per_class}\n{confusion}\n\
         ![P-R per class](pr_classes.png)\n\n![confusion matrix](confusion.png)\n\n",
        main.name
    ));
    if !descriptors.is_empty() {
        md.push_str(&format!(
            "## Descriptors (like Fig. 9)\n\n{desc_table}\n![P-R by descriptor](pr_descriptors.png)\n\n"
        ));
    }
    if !classifiers.is_empty() {
        md.push_str(&format!(
            "## Classifiers (like Fig. 10)\n\n{clf_table}\n![P-R by classifier](pr_classifiers.png)\n\n"
        ));
    }
    if let Some(v) = &data.scene {
        md.push_str(&format!(
            "## A classified test scene (like Fig. 8)\n\n{}: {} points, {} fitted fruits.\n\n\
             ![classified scene](scene.png)\n",
            v.caption,
            v.positions.len(),
            v.fruits.len()
        ));
    }
    write_text(dir, "report.md", &md, &mut files)?;

    let mut blocks = Vec::new();
    if !data.provenance.is_empty() {
        blocks.push(Block::Table(provenance_md.clone()));
    }
    blocks.push(Block::Heading(format!("{} on the test set", main.name)));
    blocks.push(Block::Text(main_note.clone()));
    blocks.push(Block::Table(per_class.clone()));
    blocks.push(Block::Table(confusion.clone()));
    blocks.push(Block::Figure(
        &fig_pr,
        "Precision–recall per class (one class against the rest)".into(),
    ));
    blocks.push(Block::Figure(
        &fig_heat,
        "Confusion matrix: rows true class, columns predicted; shade = share of the row".into(),
    ));
    if let Some(f) = &fig_desc {
        blocks.push(Block::Heading("Descriptors (like Fig. 9)".into()));
        blocks.push(Block::Table(desc_table.clone()));
        blocks.push(Block::Figure(f, "Precision–recall by descriptor".into()));
    }
    if let Some(f) = &fig_clf {
        blocks.push(Block::Heading("Classifiers (like Fig. 10)".into()));
        blocks.push(Block::Table(clf_table.clone()));
        blocks.push(Block::Figure(f, "Precision–recall by classifier".into()));
    }
    if let (Some(f), Some(v)) = (&fig_scene, &data.scene) {
        blocks.push(Block::Heading(
            "A classified test scene (like Fig. 8)".into(),
        ));
        blocks.push(Block::Figure(
            f,
            format!(
                "{}: {} points coloured by predicted class, {} fitted fruit outlines",
                v.caption,
                v.positions.len(),
                v.fruits.len()
            ),
        ));
    }
    write_text(
        dir,
        "report.html",
        &html::page(&data.title, &blocks),
        &mut files,
    )?;
    Ok(ReportOutput {
        main,
        descriptors,
        classifiers,
        files,
    })
}
