//! Tables of a report as Markdown, CSV and JSON text.
//!
//! Fractions are printed exactly (`53/59`) beside their percentage (2 decimals, rounding chosen by
//! the caller: half-even by default, or the paper's truncation). CSV and JSON carry full-precision
//! values (shortest round-trip form).

use serde_json::{Value, json};
use std::fmt::Write;

use super::evaluation::SetMetrics;
use crate::metrics::{Ratio, Rounding};

fn pct(r: &Ratio, rounding: Rounding) -> String {
    r.format_percent(2, rounding)
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".to_string(), |x| format!("{x:.digits$}"))
}

/// Table 4 layout: one row per class with recall, precision and one-vs-rest accuracy, each as
/// `percent (k/n)`, then AP and PR-AUC; a final row with the overall accuracy.
pub fn per_class_markdown(m: &SetMetrics, classes: &[String], rounding: Rounding) -> String {
    let mut s = String::new();
    s.push_str(
        "| class | support | recall % | precision % | one-vs-rest accuracy % | AP | PR-AUC |\n\
         |---|---:|---:|---:|---:|---:|---:|\n",
    );
    for (c, cm) in m.report.per_class.iter().enumerate() {
        let name = classes.get(c).map_or("?", String::as_str);
        let r = &m.ranking[c];
        let _ = writeln!(
            s,
            "| {name} | {} | {} ({}) | {} ({}) | {} ({}) | {} | {} |",
            cm.support,
            pct(&cm.recall, rounding),
            cm.recall,
            pct(&cm.precision, rounding),
            cm.precision,
            pct(&cm.accuracy, rounding),
            cm.accuracy,
            opt(r.average_precision, 4),
            opt(r.pr_auc, 4),
        );
    }
    let _ = writeln!(
        s,
        "| **overall** | {} | macro {:.2} | macro {:.2} | accuracy {} ({}) | macro {} | |",
        m.report.n,
        100.0 * m.report.macro_recall,
        100.0 * m.report.macro_precision,
        pct(&m.report.overall_accuracy, rounding),
        m.report.overall_accuracy,
        opt(m.macro_average_precision(), 4),
    );
    s
}

/// The confusion matrix as a Markdown table (rows = true class).
pub fn confusion_markdown(m: &SetMetrics, classes: &[String]) -> String {
    let mut s = String::from("| true \\ predicted |");
    for c in classes {
        let _ = write!(s, " {c} |");
    }
    s.push_str(" total |\n|---|");
    s.push_str(&"---:|".repeat(classes.len() + 1));
    s.push('\n');
    for (t, row) in m.confusion.rows().iter().enumerate() {
        let name = classes.get(t).map_or("?", String::as_str);
        let _ = write!(s, "| {name} |");
        for v in row {
            let _ = write!(s, " {v} |");
        }
        let _ = writeln!(s, " {} |", row.iter().sum::<u64>());
    }
    s
}

/// One row per set: overall accuracy, then AP per class and the macro AP, then its facts.
pub fn comparison_markdown(sets: &[SetMetrics], classes: &[String], rounding: Rounding) -> String {
    let mut fact_keys: Vec<&str> = Vec::new();
    for m in sets {
        for (k, _) in &m.facts {
            if !fact_keys.contains(&k.as_str()) {
                fact_keys.push(k);
            }
        }
    }
    let mut s = String::from("| model | accuracy % |");
    for c in classes {
        let _ = write!(s, " AP {c} |");
    }
    s.push_str(" macro AP |");
    for k in &fact_keys {
        let _ = write!(s, " {k} |");
    }
    s.push_str("\n|---|---:|");
    s.push_str(&"---:|".repeat(classes.len() + 1 + fact_keys.len()));
    s.push('\n');
    for m in sets {
        let _ = write!(
            s,
            "| {} | {} ({}) |",
            m.name,
            pct(&m.report.overall_accuracy, rounding),
            m.report.overall_accuracy
        );
        for r in &m.ranking {
            let _ = write!(s, " {} |", opt(r.average_precision, 4));
        }
        let _ = write!(s, " {} |", opt(m.macro_average_precision(), 4));
        for k in &fact_keys {
            let v = m
                .facts
                .iter()
                .find(|(fk, _)| fk == k)
                .map_or("", |(_, v)| v.as_str());
            let _ = write!(s, " {v} |");
        }
        s.push('\n');
    }
    s
}

/// CSV of per-class metrics for every set: `group,set,class,support,tp,fn,fp,tn,recall,
/// precision,ovr_accuracy,ap,pr_auc` (AP and AUC empty without positives).
pub fn per_class_csv(groups: &[(&str, &[SetMetrics])], classes: &[String]) -> String {
    let mut s = String::from(
        "group,set,class,support,tp,fn,fp,tn,recall,precision,ovr_accuracy,ap,pr_auc\n",
    );
    for (group, sets) in groups {
        for m in *sets {
            for (c, cm) in m.report.per_class.iter().enumerate() {
                let r = &m.ranking[c];
                let k = cm.counts;
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    csv_field(group),
                    csv_field(&m.name),
                    csv_field(classes.get(c).map_or("?", String::as_str)),
                    cm.support,
                    k.true_positives,
                    k.false_negatives,
                    k.false_positives,
                    k.true_negatives,
                    cm.recall.value(),
                    cm.precision.value(),
                    cm.accuracy.value(),
                    r.average_precision.map_or(String::new(), |v| v.to_string()),
                    r.pr_auc.map_or(String::new(), |v| v.to_string()),
                );
            }
        }
    }
    s
}

/// CSV of the confusion matrix: a header of predicted classes, one row per true class.
pub fn confusion_csv(m: &SetMetrics, classes: &[String]) -> String {
    let mut s = String::from("true\\predicted");
    for c in classes {
        let _ = write!(s, ",{}", csv_field(c));
    }
    s.push('\n');
    for (t, row) in m.confusion.rows().iter().enumerate() {
        s.push_str(&csv_field(classes.get(t).map_or("?", String::as_str)));
        for v in row {
            let _ = write!(s, ",{v}");
        }
        s.push('\n');
    }
    s
}

/// CSV of every P-R curve point: `group,set,class,index,threshold,precision,recall` (the final
/// (P = 1, R = 0) point has an empty threshold).
pub fn pr_curves_csv(groups: &[(&str, &[SetMetrics])], classes: &[String]) -> String {
    let mut s = String::from("group,set,class,index,threshold,precision,recall\n");
    for (group, sets) in groups {
        for m in *sets {
            for (c, r) in m.ranking.iter().enumerate() {
                if r.average_precision.is_none() {
                    continue;
                }
                let cv = &r.curve;
                for i in 0..cv.precision.len() {
                    let th = cv
                        .thresholds
                        .get(i)
                        .map_or(String::new(), |t| t.to_string());
                    let _ = writeln!(
                        s,
                        "{},{},{},{i},{th},{},{}",
                        csv_field(group),
                        csv_field(&m.name),
                        csv_field(classes.get(c).map_or("?", String::as_str)),
                        cv.precision[i],
                        cv.recall[i]
                    );
                }
            }
        }
    }
    s
}

/// Quotes a CSV field when it holds a comma, quote or newline.
pub fn csv_field(v: &str) -> String {
    if v.contains([',', '"', '\n']) {
        format!("\"{}\"", v.replace('"', "\"\""))
    } else {
        v.to_string()
    }
}

fn ratio_json(r: &Ratio) -> Value {
    json!({ "fraction": r.to_string(), "value": r.value() })
}

/// The JSON summary of one set: confusion matrix, per-class metrics with exact fractions, AP,
/// AUC, overall and macro figures, and its facts.
pub fn set_json(m: &SetMetrics, classes: &[String]) -> Value {
    let per_class: Vec<Value> = m
        .report
        .per_class
        .iter()
        .enumerate()
        .map(|(c, cm)| {
            let k = cm.counts;
            json!({
                "class": classes.get(c).cloned().unwrap_or_default(),
                "support": cm.support,
                "tp": k.true_positives, "fn": k.false_negatives,
                "fp": k.false_positives, "tn": k.true_negatives,
                "recall": ratio_json(&cm.recall),
                "precision": ratio_json(&cm.precision),
                "one_vs_rest_accuracy": ratio_json(&cm.accuracy),
                "average_precision": m.ranking[c].average_precision,
                "pr_auc_trapezoid": m.ranking[c].pr_auc,
            })
        })
        .collect();
    let facts: serde_json::Map<String, Value> = m
        .facts
        .iter()
        .map(|(k, v)| (k.clone(), Value::String(v.clone())))
        .collect();
    json!({
        "name": m.name,
        "n": m.report.n,
        "confusion": m.confusion.rows(),
        "per_class": per_class,
        "overall_accuracy": ratio_json(&m.report.overall_accuracy),
        "macro_recall": m.report.macro_recall,
        "macro_precision": m.report.macro_precision,
        "macro_average_precision": m.macro_average_precision(),
        "zero_division": m.report.zero_division,
        "facts": facts,
    })
}
