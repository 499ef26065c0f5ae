//! A self-contained HTML page: inline CSS, every figure inlined as SVG, nothing fetched from the
//! network, so `report.html` opens offline and can be mailed as one file.

use super::figure::Figure;
use super::scene::xml_escape;

/// Standard base64 (RFC 4648, with padding) of `bytes`.
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let v = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        out.push(A[(v >> 18) as usize & 63] as char);
        out.push(A[(v >> 12) as usize & 63] as char);
        out.push(if chunk.len() > 1 {
            A[(v >> 6) as usize & 63] as char
        } else {
            '='
        });
        out.push(if chunk.len() > 2 {
            A[v as usize & 63] as char
        } else {
            '='
        });
    }
    out
}

/// The SVG of a figure without any XML declaration, ready to inline in HTML.
fn inline_svg(fig: &Figure) -> &str {
    let s = fig.svg.trim_start();
    match (s.starts_with("<?xml"), s.find("?>")) {
        (true, Some(end)) => s[end + 2..].trim_start(),
        _ => s,
    }
}

/// A block of an HTML page.
#[derive(Debug, Clone)]
pub enum Block<'a> {
    /// A section heading.
    Heading(String),
    /// A paragraph of plain text (escaped).
    Text(String),
    /// A Markdown pipe table (the subset [`crate::report::tables`] writes), rendered as a table.
    Table(String),
    /// A figure, inlined as SVG, with its caption.
    Figure(&'a Figure, String),
}

/// Converts the pipe tables [`crate::report::tables`] writes to an HTML table (first row =
/// header, second = alignment, `**x**` = bold).
fn table_html(md: &str) -> String {
    let mut rows = md.lines().filter(|l| l.trim_start().starts_with('|'));
    let cells = |l: &str| -> Vec<String> {
        let t = l.trim().trim_start_matches('|').trim_end_matches('|');
        t.split('|')
            .map(|c| {
                let c = xml_escape(c.trim());
                match c.strip_prefix("**").and_then(|x| x.strip_suffix("**")) {
                    Some(b) => format!("<b>{b}</b>"),
                    None => c,
                }
            })
            .collect()
    };
    let mut out = String::from("<table>\n");
    if let Some(h) = rows.next() {
        out.push_str("<tr>");
        for c in cells(h) {
            out.push_str(&format!("<th>{c}</th>"));
        }
        out.push_str("</tr>\n");
    }
    let _align = rows.next();
    for r in rows {
        out.push_str("<tr>");
        for c in cells(r) {
            out.push_str(&format!("<td>{c}</td>"));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</table>\n");
    out
}

/// The whole page.
pub fn page(title: &str, blocks: &[Block<'_>]) -> String {
    let mut s = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{}</title>\n<style>\n\
         body {{ font-family: 'DejaVu Sans', Arial, sans-serif; margin: 2em auto; max-width: 1300px; color: #222; }}\n\
         table {{ border-collapse: collapse; margin: 0.8em 0; }}\n\
         th, td {{ border: 1px solid #bbb; padding: 4px 10px; text-align: right; }}\n\
         th:first-child, td:first-child {{ text-align: left; }}\n\
         th {{ background: #eef2f7; }}\n\
         figure {{ margin: 1em 0; }} figcaption {{ color: #555; font-size: 0.9em; }}\n\
         svg {{ max-width: 100%; height: auto; }}\n\
         </style>\n</head>\n<body>\n<h1>{}</h1>\n",
        xml_escape(title),
        xml_escape(title)
    );
    for b in blocks {
        match b {
            Block::Heading(h) => s.push_str(&format!("<h2>{}</h2>\n", xml_escape(h))),
            Block::Text(t) => s.push_str(&format!("<p>{}</p>\n", xml_escape(t))),
            Block::Table(md) => s.push_str(&table_html(md)),
            Block::Figure(fig, caption) => {
                s.push_str("<figure>\n");
                s.push_str(inline_svg(fig));
                s.push_str(&format!(
                    "\n<figcaption>{} (also <code>{}.svg</code> and <code>{}.png</code>)</figcaption>\n</figure>\n",
                    xml_escape(caption),
                    xml_escape(&fig.name),
                    xml_escape(&fig.name)
                ));
            }
        }
    }
    s.push_str("</body>\n</html>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::base64;

    #[test]
    fn base64_rfc4648_vectors() {
        let cases = [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ];
        for (i, o) in cases {
            assert_eq!(base64(i.as_bytes()), o);
        }
    }
}
