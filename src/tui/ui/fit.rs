//! Fitting text and numbers into the cells a narrow terminal leaves them.
//!
//! A table squeezed below its preferred widths cuts its cells at the right edge: `-0.169` in a
//! four-column cell reads `-0.1`, a different number. Here a number first drops decimals
//! (`-0.17`, `-0.2`), and text, or a number with no decimals left to drop, ends in `…`, so a
//! cut is always visible as one.

use ratatui::layout::{Constraint, Flex, Layout, Rect};
use ratatui::text::{Line, Span};

/// A cell's content, before it is fitted to its column.
#[derive(Clone, Debug, PartialEq)]
pub enum Fit {
    Text(String),
    /// A number with at most this many decimals.
    Num(f64, usize),
    /// Numbers separated by spaces, all with the same decimals (a probability vector).
    Nums(Vec<f64>, usize),
}

impl From<String> for Fit {
    fn from(s: String) -> Fit {
        Fit::Text(s)
    }
}

impl From<&str> for Fit {
    fn from(s: &str) -> Fit {
        Fit::Text(s.to_string())
    }
}

impl Fit {
    /// The content in at most `width` characters.
    pub fn to_width(&self, width: usize) -> String {
        match self {
            Fit::Text(s) => text(s, width),
            Fit::Num(v, d) => number(*v, *d, width),
            Fit::Nums(v, d) => numbers(v, *d, width),
        }
    }
}

/// `s` cut to `width` characters, its last one `…` when anything was cut.
pub fn text(s: &str, width: usize) -> String {
    let n = s.chars().count();
    if n <= width {
        return s.to_string();
    }
    if width == 0 {
        return String::new();
    }
    let mut out: String = s.chars().take(width - 1).collect();
    out.push('…');
    out
}

/// `v` with as many of `decimals` as fit in `width`; cut with `…` when not even the integer
/// part fits.
pub fn number(v: f64, decimals: usize, width: usize) -> String {
    (0..=decimals)
        .rev()
        .map(|d| format!("{v:.d$}"))
        .find(|s| s.chars().count() <= width)
        .unwrap_or_else(|| text(&format!("{v:.0}"), width))
}

/// Space-separated numbers with the most decimals (at most `decimals`, at least one when any
/// is asked for: probabilities rounded to 0 or 1 say nothing) that let all of them fit in
/// `width`; cut with `…` otherwise.
pub fn numbers(v: &[f64], decimals: usize, width: usize) -> String {
    let join = |d: usize| {
        v.iter()
            .map(|x| format!("{x:.d$}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    (decimals.min(1)..=decimals)
        .rev()
        .map(join)
        .find(|s| s.chars().count() <= width)
        .unwrap_or_else(|| text(&join(decimals.min(1)), width))
}

/// A styled line cut to `width` characters, ending in `…` when anything was cut.
pub fn line(l: Line<'static>, width: usize) -> Line<'static> {
    if l.width() <= width {
        return l;
    }
    let mut left = width.saturating_sub(1);
    let mut spans = Vec::new();
    for sp in l.spans {
        let n = sp.content.chars().count();
        if n <= left {
            left -= n;
            spans.push(sp);
        } else {
            let cut: String = sp.content.chars().take(left).collect();
            spans.push(Span::styled(cut, sp.style));
            break;
        }
    }
    spans.push(Span::raw("…"));
    Line::from(spans).style(l.style)
}

/// The widths ratatui's `Table` (default flex, column spacing 1, no highlight symbol) gives
/// `widths` inside `inner_width` columns.
pub fn column_widths(inner_width: u16, widths: &[Constraint]) -> Vec<usize> {
    Layout::horizontal(widths.to_vec())
        .flex(Flex::Start)
        .spacing(1)
        .split(Rect::new(0, 0, inner_width, 1))
        .iter()
        .map(|r| r.width as usize)
        .collect()
}

/// The columns a table keeps in `inner_width`: all of them when their widths (lengths, minimums
/// and spacing) fit, else without the columns of `drop_order`, first ones first, until they do.
pub fn keep_columns(inner_width: u16, widths: &[Constraint], drop_order: &[usize]) -> Vec<usize> {
    let need = |keep: &[usize]| {
        keep.iter()
            .map(|&i| match widths[i] {
                Constraint::Length(n) | Constraint::Min(n) => n as usize,
                _ => 0,
            })
            .sum::<usize>()
            + keep.len().saturating_sub(1)
    };
    let mut keep: Vec<usize> = (0..widths.len()).collect();
    for d in drop_order {
        if need(&keep) <= inner_width as usize {
            break;
        }
        keep.retain(|i| i != d);
    }
    keep
}

/// The items of `v` at `keep`.
pub fn pick<T: Clone>(v: &[T], keep: &[usize]) -> Vec<T> {
    keep.iter().filter_map(|&i| v.get(i).cloned()).collect()
}

/// One row's cells fitted to the columns `widths` get inside `inner_width`.
pub fn row(cells: &[Fit], inner_width: u16, widths: &[Constraint]) -> Vec<String> {
    let w = column_widths(inner_width, widths);
    cells
        .iter()
        .zip(w.iter().chain(std::iter::repeat(&usize::MAX)))
        .map(|(c, &w)| c.to_width(w))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_drop_decimals_before_they_are_cut() {
        assert_eq!(number(-0.169, 3, 6), "-0.169");
        assert_eq!(number(-0.169, 3, 5), "-0.17");
        assert_eq!(number(-0.169, 3, 4), "-0.2");
        assert_eq!(number(-0.169, 3, 2), "-0");
        assert_eq!(number(12345.6, 2, 4), "123…");
        assert_eq!(numbers(&[0.25, 0.75], 2, 9), "0.25 0.75");
        assert_eq!(numbers(&[0.25, 0.75], 2, 7), "0.2 0.8");
        assert_eq!(numbers(&[0.25, 0.75, 0.5], 2, 6), "0.2 0…");
    }

    #[test]
    fn text_ends_in_an_ellipsis_only_when_cut() {
        assert_eq!(text("route 3", 7), "route 3");
        assert_eq!(text("route 3", 5), "rout…");
        assert_eq!(text("ab", 0), "");
    }

    #[test]
    fn narrow_tables_drop_their_least_wanted_columns() {
        let c = [
            Constraint::Length(4),
            Constraint::Length(10),
            Constraint::Length(6),
        ];
        assert_eq!(keep_columns(22, &c, &[1, 2]), vec![0, 1, 2]);
        assert_eq!(keep_columns(21, &c, &[1, 2]), vec![0, 2]);
        assert_eq!(keep_columns(5, &c, &[1, 2]), vec![0]);
    }

    #[test]
    fn column_widths_follow_the_table_layout() {
        let c = [Constraint::Length(4), Constraint::Length(10)];
        assert_eq!(column_widths(40, &c), vec![4, 10]);
        let squeezed = column_widths(10, &c);
        assert_eq!(squeezed.iter().sum::<usize>() + 1, 10);
    }
}
