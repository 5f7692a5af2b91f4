//! The screen of `stillwater top`, drawn with ratatui from one
//! [`Snapshot`]: a title line, the process table (state, pid, epoch,
//! restarts, cycle rate, compute p50/p99 and input age p99 over the last
//! second, deadline misses and lost samples over the count window), the
//! platform (mode and target, attitude, error, tensions, brake, the
//! operator's last command and its answer) and a key line.
//!
//! Laid out for 80 × 24 (it needs [`HEIGHT`] rows); a smaller terminal
//! clips it, and nothing here indexes the buffer itself, so no size
//! panics. Angles are shown in degrees, times in µs, tensions in N; what
//! is not known or not finite is "—". Colours only without `NO_COLOR`.

use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Cell, Paragraph, Row, Table};
use ratatui::{Frame, Terminal};

use crate::snapshot::{Link, Platform, ProcState, ProcessRow, Snapshot};

/// The rows the layout needs with the standby chain (four fewer without).
pub const HEIGHT: u16 = 24;
/// Columns the screen is laid out for.
pub const WIDTH: u16 = 80;
/// Not known, or not a finite number.
pub const NONE: &str = "—";

/// The process table's columns and their widths (with the spacing of 1,
/// 80 columns in all).
const COLUMNS: [(&str, u16); 11] = [
    ("process", 12),
    ("state", 7),
    ("pid", 7),
    ("epoch", 10),
    ("rst", 3),
    ("Hz", 5),
    ("p50", 5),
    ("p99", 5),
    ("age99", 6),
    ("miss", 5),
    ("lost", 5),
];
/// Which columns stay, most important first, when the terminal is
/// narrower than 80: a column that does not fit whole is left out rather
/// than cut (a cut pid is a wrong pid).
const COLUMN_PRIORITY: [usize; 11] = [0, 1, 5, 7, 9, 10, 2, 6, 8, 4, 3];

/// The indices of the columns that fit in `width`, in table order.
pub fn visible_columns(width: u16) -> Vec<usize> {
    let mut used = 0u16;
    let mut keep: Vec<usize> = Vec::with_capacity(COLUMNS.len());
    for (k, &i) in COLUMN_PRIORITY.iter().enumerate() {
        let need = COLUMNS[i].1 + u16::from(k > 0);
        if k > 0 && used + need > width {
            continue;
        }
        used += need;
        keep.push(i);
    }
    keep.sort_unstable();
    keep
}

/// Draws `s` on the whole frame.
pub fn draw(f: &mut Frame<'_>, s: &Snapshot) {
    let color = std::env::var_os("NO_COLOR").is_none();
    let [title, procs, platform, keys] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(1 + 1 + s.processes.len() as u16),
        Constraint::Length(10),
        Constraint::Length(1),
    ])
    .areas(f.area());
    f.render_widget(Paragraph::new(title_line(s, color)), title);
    f.render_widget(process_table(s, color, procs.width), procs);
    draw_platform(f, platform, s, color);
    f.render_widget(Paragraph::new(key_line(s, color)), keys);
}

/// `s` drawn on a `width` × `height` screen, as lines of text (trailing
/// blanks removed): `stillwater top --once` without `--json`, and tests.
pub fn render_text(s: &Snapshot, width: u16, height: u16) -> Vec<String> {
    // TestBackend cannot fail (its error type is uninhabited).
    let Ok(mut t) = Terminal::new(TestBackend::new(width, height));
    if t.draw(|f| draw(f, s)).is_err() {
        return Vec::new();
    }
    buffer_lines(t.backend().buffer())
}

/// The lines of text of a buffer, trailing blanks removed.
pub fn buffer_lines(b: &Buffer) -> Vec<String> {
    let w = usize::from(b.area.width).max(1);
    b.content()
        .chunks(w)
        .map(|row| {
            let line: String = row.iter().map(|c| c.symbol()).collect();
            line.trim_end().to_string()
        })
        .collect()
}

fn style(color: bool, c: Color) -> Style {
    if color {
        Style::new().fg(c)
    } else {
        Style::new()
    }
}

fn title_line(s: &Snapshot, color: bool) -> Line<'static> {
    let link = if s.link == Link::Connected {
        Span::styled(s.link.describe(), style(color, Color::Green))
    } else {
        Span::styled(s.link.describe(), style(color, Color::Yellow))
    };
    Line::from(vec![
        Span::styled(
            " stillwater top ",
            Style::new().add_modifier(Modifier::BOLD),
        ),
        Span::raw(format!(
            "{} · supervisor {} · ",
            s.run_dir, s.supervisor_pid
        )),
        link,
    ])
}

fn key_line(s: &Snapshot, color: bool) -> Line<'static> {
    let mut spans = vec![Span::raw(format!(
        " q quit · seen {:.1} s · {}",
        s.window_s, s.prefix
    ))];
    if let Some(e) = &s.link_error {
        spans.push(Span::styled(format!(" · {e}"), style(color, Color::Red)));
    }
    Line::from(spans)
}

fn process_table(s: &Snapshot, color: bool, width: u16) -> Table<'static> {
    let cols = visible_columns(width);
    let bold = Style::new().add_modifier(Modifier::BOLD);
    let header = Row::new(cols.iter().map(|&i| Cell::from(COLUMNS[i].0).style(bold)));
    let rows: Vec<Row<'static>> = s
        .processes
        .iter()
        .map(|p| {
            let mut cells = process_cells(p, color);
            let kept: Vec<Cell<'static>> = cols
                .iter()
                .filter_map(|&i| cells.get_mut(i).map(std::mem::take))
                .collect();
            Row::new(kept)
        })
        .collect();
    let title = format!(
        " processes · compute p50/p99, input age p99: µs, last 1 s · miss, lost: {} s ",
        fmt_secs(s.count_window_s)
    );
    let widths: Vec<Constraint> = cols
        .iter()
        .map(|&i| Constraint::Length(COLUMNS[i].1))
        .collect();
    Table::new(rows, widths)
        .header(header)
        .column_spacing(1)
        .block(Block::new().borders(Borders::TOP).title(title))
}

/// The cells of one process, one per entry of [`COLUMNS`].
fn process_cells(p: &ProcessRow, color: bool) -> Vec<Cell<'static>> {
    let state_color = match p.state {
        ProcState::Running => Color::Green,
        ProcState::Stale => Color::Yellow,
        ProcState::Dead => Color::Red,
        ProcState::Pending => Color::Gray,
    };
    let opt = |v: Option<String>| v.unwrap_or_else(|| NONE.to_string());
    let right = |t: String| Cell::from(Line::from(t).right_aligned());
    vec![
        Cell::from(p.name.clone()),
        Cell::from(Span::styled(p.state.name(), style(color, state_color))),
        right(opt(p.pid.map(|x| x.to_string()))),
        right(opt(p.epoch.map(|x| x.to_string()))),
        right(opt(p.restarts.map(|x| x.to_string()))),
        right(opt(p.cycle_rate_hz.and_then(fmt_rate))),
        right(opt(p.compute_p50_us.and_then(fmt_us))),
        right(opt(p.compute_p99_us.and_then(fmt_us))),
        right(opt(p.input_age_p99_us.and_then(fmt_us))),
        right(opt(p.deadline_misses.map(fmt_count))),
        right(opt(p.lost.map(fmt_count))),
    ]
}

/// Seconds, whole when they nearly are (10), else with a tenth (1.2).
pub fn fmt_secs(s: f64) -> String {
    if (s - s.round()).abs() < 0.05 {
        format!("{s:.0}")
    } else {
        format!("{s:.1}")
    }
}

/// A rate in Hz, whole.
pub fn fmt_rate(hz: f64) -> Option<String> {
    hz.is_finite().then(|| format!("{hz:.0}"))
}

/// A time in µs in at most 5 characters: 3.21, 15.3, 1234, 0.2s.
pub fn fmt_us(us: f64) -> Option<String> {
    if !us.is_finite() || us < 0.0 {
        return None;
    }
    Some(if us < 10.0 {
        format!("{us:.2}")
    } else if us < 100.0 {
        format!("{us:.1}")
    } else if us < 100_000.0 {
        format!("{us:.0}")
    } else {
        format!("{:.1}s", us / 1e6)
    })
}

/// A count in at most 5 characters.
pub fn fmt_count(n: u64) -> String {
    if n < 100_000 {
        n.to_string()
    } else if n < 10_000_000 {
        format!("{}k", n / 1000)
    } else {
        format!("{}M", n / 1_000_000)
    }
}

/// An angle in degrees, signed, 3 decimals (absurd ones in exponent
/// form, so they keep their column), or "—".
pub fn fmt_deg(d: Option<f64>) -> String {
    match d {
        Some(d) if d.is_finite() && d.abs() < 100_000.0 => format!("{d:+.3}°"),
        Some(d) if d.is_finite() => format!("{d:+.1e}°"),
        _ => NONE.to_string(),
    }
}

/// Three angles as `α +1.000°  β -0.500°  γ +0.000°`, fixed width.
fn angles(a: &[Option<f64>; 3]) -> String {
    format!(
        "α {:>9}  β {:>9}  γ {:>9}",
        fmt_deg(a[0]),
        fmt_deg(a[1]),
        fmt_deg(a[2])
    )
}

fn newtons(t: &[Option<f64>; 4]) -> String {
    t.iter()
        .map(|x| match x {
            Some(v) if v.is_finite() => format!("{v:6.1}"),
            _ => format!("{NONE:>6}"),
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn label(l: &'static str) -> Span<'static> {
    Span::styled(
        format!(" {l:<9} "),
        Style::new().add_modifier(Modifier::BOLD),
    )
}

fn draw_platform(f: &mut Frame<'_>, area: Rect, s: &Snapshot, color: bool) {
    let p = &s.platform;
    let scenario = p
        .scenario_s
        .map_or_else(String::new, |t| format!("scenario {t:.3} s "));
    let block = Block::new()
        .borders(Borders::TOP)
        .title(" platform ")
        .title(Line::from(scenario).right_aligned());
    f.render_widget(Paragraph::new(platform_lines(p, color)).block(block), area);
}

/// The platform section's lines, one per label.
fn platform_lines(p: &Platform, color: bool) -> Vec<Line<'static>> {
    let no = |t: &str| Span::styled(t.to_string(), style(color, Color::DarkGray));
    let mut lines = Vec::with_capacity(9);
    match &p.status {
        Some(st) => {
            let moving = if st.moving { ", moving" } else { "" };
            let slew = st
                .slew_deg_s
                .map_or_else(String::new, |v| format!("   slew {v:.1}°/s"));
            lines.push(Line::from(vec![
                label("mode"),
                Span::raw(format!("{}{moving}{slew}", st.mode)),
            ]));
            let target = match st.target_frame {
                Some(frame) => Span::raw(format!("{}  in {{{frame}}}", angles(&st.target_deg))),
                None => no(NONE),
            };
            lines.push(Line::from(vec![label("target"), target]));
        }
        None => {
            lines.push(Line::from(vec![label("mode"), no("no status yet")]));
            lines.push(Line::from(vec![label("target"), no(NONE)]));
        }
    }
    let angle_line = |l: &'static str, a: Option<[Option<f64>; 3]>, tail: &str| match a {
        Some(a) => Line::from(vec![label(l), Span::raw(format!("{}{tail}", angles(&a)))]),
        None => Line::from(vec![label(l), no(NONE)]),
    };
    lines.push(angle_line("attitude", p.attitude_deg, "  in {O}"));
    lines.push(angle_line("error", p.error_deg, "  reference - attitude"));
    lines.push(match (&p.tensions_n, &p.tension_setpoints_n) {
        (Some(t), sp) => {
            let set = sp
                .as_ref()
                .map_or_else(String::new, |sp| format!("  set {}", newtons(sp)));
            Line::from(vec![
                label("tensions"),
                Span::raw(format!("{} N{set}", newtons(t))),
            ])
        }
        (None, _) => Line::from(vec![label("tensions"), no(NONE)]),
    });
    lines.push(match p.braked {
        Some(true) => Line::from(vec![
            label("brake"),
            Span::styled(
                "BRAKED",
                style(color, Color::Red).add_modifier(Modifier::BOLD),
            ),
        ]),
        Some(false) => Line::from(vec![label("brake"), Span::raw("released")]),
        None => Line::from(vec![label("brake"), no(NONE)]),
    });
    match &p.last_command {
        Some(c) => {
            let slew = match c.slew_deg_s {
                Some(v) if v > 0.0 => format!("  slew {v:.1}°/s"),
                _ => String::new(),
            };
            lines.push(Line::from(vec![
                label("command"),
                Span::raw(format!("{:<12} {}{slew}", c.mode, angles(&c.target_deg))),
            ]));
            let verdict = if c.accepted {
                Span::styled("accepted", style(color, Color::Green))
            } else {
                Span::styled(
                    format!("refused: {}", c.refusal.as_deref().unwrap_or("?")),
                    style(color, Color::Red),
                )
            };
            let totals = p.status.as_ref().map_or_else(String::new, |st| {
                format!(
                    " · {} accepted, {} refused",
                    st.accepted_total, st.refused_total
                )
            });
            lines.push(Line::from(vec![
                label("answer"),
                verdict,
                Span::raw(format!(
                    " · {:.1} s ago · pid {}{totals}",
                    c.age_s, c.issuer_pid
                )),
            ]));
        }
        None => {
            let why = if p.status.is_some() {
                "none since the monitor started"
            } else {
                "no status yet"
            };
            lines.push(Line::from(vec![label("command"), no(why)]));
            lines.push(Line::from(vec![label("answer"), no(NONE)]));
        }
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::snapshot::{CommandView, StatusView};

    fn snapshot() -> Snapshot {
        let processes = shared_types::topology::PROCESSES
            .iter()
            .enumerate()
            .map(|(i, spec)| ProcessRow {
                name: spec.name.to_string(),
                state: [
                    ProcState::Running,
                    ProcState::Stale,
                    ProcState::Dead,
                    ProcState::Pending,
                ][i % 4],
                pid: Some(4_194_304 - i as u32),
                epoch: Some(u32::MAX - i as u32),
                restarts: Some(i as u32),
                heartbeat: Some(10),
                stats_age_s: Some(0.1),
                cycles: Some(12_000),
                cycle_rate_hz: Some(1000.4),
                compute_p50_us: Some(3.21),
                compute_p99_us: Some(15.3),
                input_age_p99_us: Some(f64::NAN),
                deadline_misses: Some(123_456),
                lost: Some(2),
            })
            .collect();
        Snapshot {
            run_dir: "/tmp/toprun".into(),
            supervisor_pid: 4242,
            supervisor_alive: true,
            prefix: "sw4242_ab_".into(),
            link: Link::Connected,
            link_error: None,
            window_s: 12.0,
            rate_window_s: 1.0,
            count_window_s: 10.0,
            processes,
            platform: Platform {
                status: Some(StatusView {
                    mode: "world-hold".into(),
                    target_frame: Some("S"),
                    target_deg: [Some(1.0), Some(-2.5), None],
                    slew_deg_s: Some(10.0),
                    moving: true,
                    reference_deg: [Some(0.0); 3],
                    accepted_total: 3,
                    refused_total: 1,
                    age_s: 0.05,
                }),
                last_command: Some(CommandView {
                    seq: 99,
                    issuer_pid: 777,
                    mode: "carrier-hold".into(),
                    target_deg: [Some(-180.0), Some(90.0), Some(0.0)],
                    slew_deg_s: Some(5.0),
                    accepted: false,
                    refusal: Some("out-of-range".into()),
                    age_s: 1.5,
                }),
                attitude_deg: Some([Some(0.012), None, Some(-0.1)]),
                reference_deg: Some([Some(0.0); 3]),
                error_deg: Some([Some(-0.012), None, Some(0.1)]),
                torque_age_s: Some(0.01),
                tensions_n: Some([Some(85.7), Some(124.1), None, Some(101.3)]),
                tension_setpoints_n: Some([Some(85.0); 4]),
                braked: Some(false),
                scenario_s: Some(12.345),
                plant_age_s: Some(0.01),
            },
        }
    }

    #[test]
    fn fits_80_by_24_with_every_process_and_label() {
        let s = snapshot();
        let lines = render_text(&s, 80, 24);
        assert_eq!(lines.len(), 24);
        let text = lines.join("\n");
        for spec in shared_types::topology::PROCESSES {
            let row = lines
                .iter()
                .find(|l| l.starts_with(spec.name))
                .unwrap_or_else(|| panic!("no row of {}:\n{text}", spec.name));
            // The widest values fit their columns whole.
            assert!(row.contains("4194"), "{row}");
        }
        for label in [
            "mode", "target", "attitude", "error", "tensions", "brake", "command", "answer",
        ] {
            assert!(
                lines.iter().any(|l| l.starts_with(&format!(" {label} "))),
                "no {label} line:\n{text}"
            );
        }
        for want in [
            "world-hold, moving",
            "+1.000°",
            "in {S}",
            "refused: out-of-range",
            "124.1",
            "released",
            "scenario 12.345 s",
            "123k",
            "1000",
            "3.21",
            "15.3",
            "q quit",
        ] {
            assert!(text.contains(want), "no {want:?} in:\n{text}");
        }
        // Unknown and non-finite values are dashes.
        assert!(text.contains(NONE));
        assert!(lines.iter().all(|l| l.chars().count() <= 80));
        assert!(lines[usize::from(HEIGHT)..].iter().all(|l| l.is_empty()));
    }

    #[test]
    fn nothing_known_yet_and_small_terminals() {
        let mut s = snapshot();
        s.platform = Platform::default();
        s.link = Link::Failed;
        s.link_error = Some("cannot open diag/stats".into());
        for p in &mut s.processes {
            *p = ProcessRow {
                name: p.name.clone(),
                state: ProcState::Pending,
                pid: None,
                epoch: None,
                restarts: None,
                heartbeat: None,
                stats_age_s: None,
                cycles: None,
                cycle_rate_hz: None,
                compute_p50_us: None,
                compute_p99_us: None,
                input_age_p99_us: None,
                deadline_misses: None,
                lost: None,
            };
        }
        let text = render_text(&s, 80, 24).join("\n");
        assert!(text.contains("no status yet"), "{text}");
        assert!(text.contains("cannot open diag/stats"), "{text}");
        assert!(text.contains("pending"), "{text}");
        // Smaller terminals clip; none panics.
        for (w, h) in [
            (0, 0),
            (1, 1),
            (20, 5),
            (79, 23),
            (40, 24),
            (80, 3),
            (200, 60),
        ] {
            let lines = render_text(&snapshot(), w, h);
            assert_eq!(
                lines.len(),
                usize::from(h) * usize::from(w.min(1)),
                "{w}x{h}"
            );
            let _ = render_text(&s, w, h);
        }
    }

    #[test]
    fn narrow_terminals_drop_whole_columns() {
        assert_eq!(visible_columns(80), (0..11).collect::<Vec<_>>());
        assert_eq!(visible_columns(200).len(), 11);
        // 79: the epoch (the least important) goes.
        assert_eq!(visible_columns(79), vec![0, 1, 2, 4, 5, 6, 7, 8, 9, 10]);
        assert_eq!(visible_columns(40), vec![0, 1, 5, 7, 9]);
        assert_eq!(visible_columns(0), vec![0]);
        let lines = render_text(&snapshot(), 60, 24);
        let row = lines
            .iter()
            .find(|l| l.starts_with("sim-hardware"))
            .unwrap();
        // Whole pids, no epoch column.
        assert!(row.contains(" 4194304 "), "{row}");
        assert!(!row.contains("4294967295"), "{row}");
    }

    #[test]
    fn number_formats() {
        assert_eq!(fmt_us(3.214).as_deref(), Some("3.21"));
        assert_eq!(fmt_us(15.34).as_deref(), Some("15.3"));
        assert_eq!(fmt_us(1234.4).as_deref(), Some("1234"));
        assert_eq!(fmt_us(250_000.0).as_deref(), Some("0.2s"));
        assert_eq!(fmt_us(f64::NAN), None);
        assert_eq!(fmt_rate(f64::INFINITY), None);
        assert_eq!(
            (fmt_secs(10.0), fmt_secs(9.98), fmt_secs(1.2)),
            ("10".into(), "10".into(), "1.2".into())
        );
        assert_eq!(fmt_count(99_999), "99999");
        assert_eq!(fmt_count(123_456), "123k");
        assert!(fmt_count(u64::MAX).ends_with('M'));
        assert_eq!(fmt_deg(Some(-0.5)), "-0.500°");
        assert_eq!(fmt_deg(Some(f64::NAN)), NONE);
        assert_eq!(fmt_deg(Some(5.7e301)), "+5.7e301°");
        assert_eq!(fmt_deg(None), NONE);
    }
}
