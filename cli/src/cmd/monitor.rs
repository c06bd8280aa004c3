//! `twinlayer monitor`: a terminal view of a running system — its members,
//! step and pace, the attacks in force, both layers' tracking errors as a
//! live plot, the last events — with keys to pause, resume and start or stop
//! a DoS. It only reads `ctl status` and sends `ctl` commands, so a monitor
//! that crashes or is closed never disturbs the run.

use std::time::{Duration, Instant};

use clap::Args;
use ratatui::Frame;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, List, ListItem, Paragraph, Row, Table, Wrap};
use twinlayer_core::live::Change;
use twinlayer_wire::control::{Answer, Command, Status};

use crate::Exit;

/// `twinlayer monitor`.
#[derive(Debug, Clone, Args)]
pub struct MonitorArgs {
    /// The run, as for `ctl --run` (default: the only one running).
    #[arg(long)]
    pub run: Option<String>,
    /// Milliseconds between looks at the run.
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(20..=10_000))]
    pub interval: u64,
}

/// What the monitor shows besides the status: the last key's outcome.
#[derive(Debug, Clone, Default)]
pub struct View {
    /// The reply to the last command sent, or why the status is stale.
    pub note: String,
}

/// Draws one frame for `status` (`None`: not known yet). Sized for a
/// terminal of 80×24 and up: the header wraps when it is wider than the
/// screen, the member list takes the rows it needs (the events' panel
/// gives them up, down to three events), and what still does not fit is
/// said in the panel's title.
pub fn render(frame: &mut Frame<'_>, status: Option<&Status>, view: &View) {
    let area = frame.area();
    let Some(s) = status else {
        frame.render_widget(
            Paragraph::new(format!("waiting for the run's status… {}", view.note))
                .wrap(Wrap { trim: true })
                .block(Block::default().borders(Borders::ALL).title(" twinlayer monitor ")),
            area,
        );
        return;
    };
    let header = header(s);
    let inner = area.width.saturating_sub(2).max(1) as usize;
    let header_lines = header.width().div_ceil(inner).clamp(1, 3) as u16;
    let keys = format!("p pause  r resume  d DoS on every link (20 steps)  s stop DoS  q quit   {}", view.note);
    let keys_lines = (keys.chars().count().div_ceil(area.width.max(1) as usize)).clamp(1, 2) as u16;
    // The members' table: its rows, a header and borders; the rest of the
    // height below the header and keys goes to it first, leaving the
    // bottom panels at least 5 rows (3 events).
    let free = area.height.saturating_sub(header_lines + 2 + keys_lines);
    let wanted = s.members.len() as u16 + 3;
    let middle_rows = wanted.max(free.saturating_sub(10)).min(free.saturating_sub(5)).max(4);
    let rows = Layout::vertical([
        Constraint::Length(header_lines + 2),
        Constraint::Length(middle_rows),
        Constraint::Min(5),
        Constraint::Length(keys_lines),
    ])
    .split(area);
    frame.render_widget(
        Paragraph::new(header).wrap(Wrap { trim: true }).block(Block::default().borders(Borders::ALL).title(format!(
            " twinlayer monitor — {} ({}) ",
            s.scenario,
            folder_name(&s.folder)
        ))),
        rows[0],
    );

    let middle = Layout::horizontal([Constraint::Length(44), Constraint::Min(30)]).split(rows[1]);
    render_members(frame, s, middle[0]);
    render_errors(frame, s, middle[1]);

    let bottom = Layout::horizontal([Constraint::Percentage(45), Constraint::Percentage(55)]).split(rows[2]);
    render_attacks(frame, s, bottom[0]);
    render_events(frame, s, bottom[1]);
    frame.render_widget(Paragraph::new(keys).wrap(Wrap { trim: true }), rows[3]);
}

/// The step, pace, window and epoch, on one line (wrapped when it is wider
/// than the screen).
fn header(s: &Status) -> Line<'static> {
    let pace = s.rate.map_or("as fast as it goes".to_owned(), |hz| format!("{hz} steps/s"));
    let state = if s.paused { "PAUSED" } else { "running" };
    Line::from(vec![
        Span::styled(format!("step {} / {}", s.step, s.steps), Style::default().add_modifier(Modifier::BOLD)),
        Span::raw(format!(
            "  {state}  pace {pace} (measured {:.1})  window {}  epoch {}",
            s.measured_rate, s.window, s.epoch
        )),
    ])
}

/// The members' table: as many as `area` holds, the title saying how many
/// more there are; a host column when members run on several hosts.
fn render_members(frame: &mut Frame<'_>, s: &Status, area: ratatui::layout::Rect) {
    let shown = (area.height.saturating_sub(3) as usize).min(s.members.len());
    let hosts = s.members.iter().any(|m| m.host.is_some());
    let members: Vec<Row> = s
        .members
        .iter()
        .take(shown)
        .map(|m| {
            let mut cells =
                vec![m.member.clone(), m.pid.to_string(), m.incarnation.to_string(), m.last_step.to_string()];
            if hosts {
                cells.push(m.host.clone().unwrap_or_else(|| "here".to_owned()));
            }
            Row::new(cells)
        })
        .collect();
    let mut widths = vec![Constraint::Length(11), Constraint::Length(8), Constraint::Length(3), Constraint::Length(9)];
    let mut heading = vec!["member", "pid", "inc", "last step"];
    if hosts {
        widths.push(Constraint::Length(8));
        heading.push("host");
    }
    let title = match s.members.len() - shown {
        0 => " members ".to_owned(),
        hidden => format!(" members ({hidden} more in `ctl status`) "),
    };
    frame.render_widget(
        Table::new(members, widths)
            .header(Row::new(heading).style(Style::default().add_modifier(Modifier::BOLD)))
            .block(Block::default().borders(Borders::ALL).title(title)),
        area,
    );
}

/// `text` in lines of at most `width` characters, broken between words
/// (a word longer than a line across lines).
fn wrapped(text: &str, width: usize) -> Vec<String> {
    let width = width.max(1);
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for word in text.split(' ') {
        let mut word: Vec<char> = word.chars().collect();
        loop {
            let used = line.chars().count();
            let room = if used == 0 { width } else { width.saturating_sub(used + 1) };
            if word.len() <= room {
                if used > 0 {
                    line.push(' ');
                }
                line.extend(word);
                break;
            }
            if used > 0 {
                lines.push(std::mem::take(&mut line));
                continue;
            }
            lines.push(word.drain(..width).collect());
        }
    }
    lines.push(line);
    lines
}

/// The items of a panel `area` wide and high, each wrapped to its width:
/// from the first (or, `newest`, the last) as many as fit whole, then a
/// line saying how many more there are (finding: the attacks' panel showed
/// three of four and said nothing, long lines were cut).
fn fitted(items: &[(String, Style)], area: ratatui::layout::Rect, newest: bool) -> Vec<ListItem<'static>> {
    let (width, rows) = (area.width.saturating_sub(2) as usize, area.height.saturating_sub(2) as usize);
    let wrapped: Vec<(Vec<String>, Style)> = items.iter().map(|(t, s)| (wrapped(t, width), *s)).collect();
    let total: usize = wrapped.iter().map(|w| w.0.len()).sum();
    let order: Vec<usize> = if newest { (0..wrapped.len()).rev().collect() } else { (0..wrapped.len()).collect() };
    let room = if total <= rows { rows } else { rows.saturating_sub(1) };
    let (mut used, mut shown) = (0, Vec::new());
    for i in order {
        if used + wrapped[i].0.len() > room {
            break;
        }
        used += wrapped[i].0.len();
        shown.push(i);
    }
    shown.sort_unstable();
    let hidden = wrapped.len() - shown.len();
    let mut out: Vec<ListItem<'static>> = Vec::new();
    let more = ListItem::new(format!("… {hidden} more in `ctl status`")).style(Style::default().fg(Color::DarkGray));
    if hidden > 0 && newest {
        out.push(more.clone());
    }
    for i in shown {
        let (lines, style) = &wrapped[i];
        out.push(ListItem::new(lines.iter().map(|l| Line::from(l.clone())).collect::<Vec<_>>()).style(*style));
    }
    if hidden > 0 && !newest {
        out.push(more);
    }
    out
}

/// The attacks in force, the alarms up (the oldest, and how many more) and
/// the changes pending.
fn render_attacks(frame: &mut Frame<'_>, s: &Status, area: ratatui::layout::Rect) {
    let plain = Style::default();
    let mut attacks: Vec<(String, Style)> = s.attacks.iter().map(|a| (a.clone(), plain)).collect();
    if !s.alarms.is_empty() {
        let alarms = crate::cmd::ctl::alarms_shown(&s.alarms, 1).join(", ");
        attacks.push((format!("alarms: {alarms}"), Style::default().fg(Color::Red)));
    }
    attacks.extend(s.pending.iter().map(|p| (format!("pending: {p}"), plain)));
    if attacks.is_empty() {
        attacks.push(("none".into(), plain));
    }
    let list = List::new(fitted(&attacks, area, false));
    frame.render_widget(list.block(Block::default().borders(Borders::ALL).title(" attacks ")), area);
}

/// The newest events, as many as fit.
fn render_events(frame: &mut Frame<'_>, s: &Status, area: ratatui::layout::Rect) {
    let events: Vec<(String, Style)> = s.events.iter().map(|e| (e.clone(), Style::default())).collect();
    let list = List::new(fitted(&events, area, true));
    frame.render_widget(list.block(Block::default().borders(Borders::ALL).title(" last events ")), area);
}

/// The run folder's name (its path is in `ctl status`).
fn folder_name(folder: &str) -> &str {
    std::path::Path::new(folder).file_name().and_then(|n| n.to_str()).unwrap_or(folder)
}

fn render_errors(frame: &mut Frame<'_>, s: &Status, area: ratatui::layout::Rect) {
    let tl: Vec<(f64, f64)> = s.errors.iter().filter(|e| !e.1.is_nan()).map(|&(k, et, _)| (k as f64, et)).collect();
    let cpl: Vec<(f64, f64)> = s.errors.iter().map(|&(k, _, e)| (k as f64, e)).collect();
    let (x0, x1) = match (s.errors.first(), s.errors.last()) {
        (Some(a), Some(b)) if b.0 > a.0 => (a.0 as f64, b.0 as f64),
        (Some(a), _) => (a.0 as f64, a.0 as f64 + 1.0),
        _ => (0.0, 1.0),
    };
    let top =
        s.errors.iter().map(|&(_, a, b)| if a.is_nan() { b } else { a.max(b) }).fold(0.0, f64::max).max(1e-3) * 1.1;
    fn line<'a>(name: &'static str, color: Color, data: &'a [(f64, f64)]) -> Dataset<'a> {
        let style = Style::default().fg(color);
        Dataset::default().name(name).marker(Marker::Braille).graph_type(GraphType::Line).style(style).data(data)
    }
    let mut datasets = Vec::new();
    // The legend is the title: inside the plot it stood where new steps
    // arrive (finding).
    let mut title = vec![Span::raw(" max |error|: ")];
    if !tl.is_empty() {
        datasets.push(line("TL max |ẽ|", Color::Cyan, &tl));
        title.push(Span::styled("TL ẽ", Style::default().fg(Color::Cyan)));
        title.push(Span::raw(", "));
    }
    datasets.push(line("CPL max |e|", Color::Yellow, &cpl));
    title.push(Span::styled("CPL e", Style::default().fg(Color::Yellow)));
    title.push(Span::raw(" "));
    let chart = Chart::new(datasets)
        .legend_position(None)
        .block(Block::default().borders(Borders::ALL).title(Line::from(title)))
        .x_axis(Axis::default().title("k").bounds([x0, x1]).labels([format!("{x0:.0}"), format!("{x1:.0}")]))
        .y_axis(Axis::default().bounds([0.0, top]).labels(["0".to_owned(), format!("{top:.2}")]));
    frame.render_widget(chart, area);
}

/// Runs the monitor until `q` (or Esc), or until the run ends.
pub fn run(args: &MonitorArgs) -> anyhow::Result<Exit> {
    let run = crate::cmd::ctl::find(args.run.as_deref())?;
    let pid = run.pid;
    let session = crate::cmd::ctl::Session::open(run, &format!("monitor-{}", std::process::id()))?;
    // Unanswered or refused: either is told with its causes (`{:#}`).
    let call = |c: &Command| -> anyhow::Result<Answer> { Ok(session.request(c, Duration::from_secs(2))??) };
    // SIGTERM and SIGHUP end the loop like `q`, so the terminal is restored.
    let ended = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGHUP] {
        signal_hook::flag::register(sig, std::sync::Arc::clone(&ended))?;
    }
    let mut terminal = ratatui::init();
    let mut status: Option<Status> = None;
    let mut view = View::default();
    let every = Duration::from_millis(args.interval);
    let mut next = Instant::now();
    let outcome = loop {
        if ended.load(std::sync::atomic::Ordering::Relaxed) {
            break Ok(String::new());
        }
        if Instant::now() >= next {
            next = Instant::now() + every;
            match call(&Command::Status) {
                Ok(Answer::Status(s)) => status = Some(*s),
                Ok(_) => {}
                Err(e) => {
                    if !twinlayer_ipc::registry::alive(pid) {
                        break Ok(format!(
                            "the run ended (last seen at step {})",
                            status.as_ref().map_or(0, |s| s.step)
                        ));
                    }
                    view.note = format!("status: {e:#}");
                }
            }
        }
        if let Err(e) = terminal.draw(|f| render(f, status.as_ref(), &view)) {
            break Err(anyhow::anyhow!("cannot draw: {e}"));
        }
        // Errors end the loop, not the function: the terminal is restored below.
        // At most 100 ms, so a signal is noticed soon.
        let key = match event::poll(next.saturating_duration_since(Instant::now()).min(Duration::from_millis(100))) {
            Ok(true) => match event::read() {
                Ok(Event::Key(k)) if k.kind == KeyEventKind::Press => Some(k),
                Ok(_) => None,
                Err(e) => break Err(e.into()),
            },
            Ok(false) => None,
            Err(e) => break Err(e.into()),
        };
        if let Some(k) = key {
            let command = match k.code {
                KeyCode::Char('q') | KeyCode::Esc => break Ok(String::new()),
                KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => break Ok(String::new()),
                KeyCode::Char('p') => Command::Pause,
                KeyCode::Char('r') => Command::Resume,
                KeyCode::Char('d') => Command::Change(Change::DosStart { links: None, steps: Some(20) }),
                KeyCode::Char('s') => Command::Change(Change::DosStop),
                _ => continue,
            };
            view.note = match call(&command) {
                Ok(Answer::Accepted { step, effect, .. }) => format!("{command}: k = {step}: {effect}"),
                Ok(_) => format!("{command}: done"),
                Err(e) => format!("{command}: refused: {e:#}"),
            };
            next = Instant::now();
        }
    };
    ratatui::restore();
    let message = outcome?;
    if !message.is_empty() {
        crate::say!("{message}");
    }
    Ok(Exit::Ok)
}

#[cfg(test)]
mod tests {
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;

    use super::*;
    use twinlayer_wire::control::MemberStatus;

    fn status() -> Status {
        Status {
            run: "r@/runs/r".into(),
            folder: "runs/r".into(),
            scenario: "paper".into(),
            pid: 100,
            step: 412,
            steps: 1000,
            paused: true,
            rate: Some(50.0),
            measured_rate: 49.8,
            window: 1,
            epoch: 2,
            members: vec![
                MemberStatus { member: "leader".into(), pid: 101, incarnation: 0, last_step: 412, host: None },
                MemberStatus { member: "agent-2".into(), pid: 140, incarnation: 1, last_step: 412, host: None },
            ],
            attacks: vec!["DoS on every link until k = 430".into()],
            pending: vec![],
            events: vec!["398: agent-2 killed by ctl".into(), "398: agent-2 respawned (incarnation 1)".into()],
            errors: (300..=412).map(|k| (k, 0.3 + 0.001 * (k - 300) as f64, 0.4)).collect(),
            alarms: vec![
                "chi2 on 0->1 (TL) since 400".into(),
                "cusum on 0->1 (TL) since 400".into(),
                "chi2 on 0->3 (TL) since 401".into(),
            ],
        }
    }

    /// Guards the monitor's rendering of a fixed state (a buffer snapshot):
    /// the header, the members with their incarnations, the attacks, the
    /// events, the plot's legend and the keys are where a person looks.
    #[test]
    fn renders_a_fixed_state() {
        let mut terminal = Terminal::new(TestBackend::new(120, 32)).unwrap();
        let view = View { note: "pause: k = 413: paused before step 413".into() };
        terminal.draw(|f| render(f, Some(&status()), &view)).unwrap();
        let buffer = terminal.backend().buffer().clone();
        let lines: Vec<String> = (0..buffer.area.height)
            .map(|y| (0..buffer.area.width).map(|x| buffer[(x, y)].symbol().to_owned()).collect())
            .collect();
        let screen = lines.join("\n");
        for text in [
            "twinlayer monitor — paper (r)",
            "step 412 / 1000",
            "PAUSED",
            "pace 50 steps/s (measured 49.8)",
            "epoch 2",
            "agent-2     140      1   412",
            "DoS on every link until k = 430",
            "alarms: chi2 on 0->1 (TL) since 400, +2 more",
            "398: agent-2 killed by ctl",
            "max |error|: TL ẽ, CPL e",
            "p pause  r resume",
            "paused before step 413",
        ] {
            assert!(screen.contains(text), "the screen lacks {text:?}:\n{screen}");
        }
        // The fixed state gives the same screen every time.
        let mut again = Terminal::new(TestBackend::new(120, 32)).unwrap();
        again.draw(|f| render(f, Some(&status()), &view)).unwrap();
        assert_eq!(again.backend().buffer(), &buffer);
    }

    /// Guards the monitor at 80×24 (finding: it cut the member list and the
    /// header): the paper's 11 members, the whole header, the newest event
    /// and the keys are on screen; with more members than rows, the title
    /// says how many are not shown; members on other hosts get a column.
    #[test]
    fn fits_80_by_24() {
        let mut s = status();
        let roles = ["leader", "attacker"].map(String::from);
        let followers = (1..=4).flat_map(|i| [format!("twin-{i}"), format!("agent-{i}")]);
        s.members = roles
            .into_iter()
            .chain(followers)
            .enumerate()
            .map(|(i, m)| MemberStatus { member: m, pid: 2000 + i as u32, incarnation: 0, last_step: 412, host: None })
            .collect();
        s.events = (0..12).map(|i| format!("{}: event {i}", 300 + i)).collect();
        s.rate = None;
        s.measured_rate = 1234.5;
        let screen = |s: &Status, w: u16, h: u16| {
            let mut terminal = Terminal::new(TestBackend::new(w, h)).unwrap();
            terminal.draw(|f| render(f, Some(s), &View::default())).unwrap();
            let buffer = terminal.backend().buffer().clone();
            (0..h)
                .map(|y| (0..w).map(|x| buffer[(x, y)].symbol().to_owned()).collect::<String>())
                .collect::<Vec<_>>()
                .join("\n")
        };
        let small = screen(&s, 80, 24);
        for m in &s.members {
            assert!(small.contains(&format!("{:<11} {:<8}", m.member, m.pid)), "{} is cut:\n{small}", m.member);
        }
        for text in
            ["step 412 / 1000", "pace as fast as it goes", "(measured 1234.5)", "epoch 2", "311: event 11", "q quit"]
        {
            assert!(small.contains(text), "the screen lacks {text:?}:\n{small}");
        }
        assert!(!small.contains("more:"), "{small}");
        s.members.extend(s.members.clone());
        let crowded = screen(&s, 80, 24);
        assert!(crowded.contains("members (9 more in `ctl status`)"), "{crowded}");
        s.members[3].host = Some("edge".into());
        let placed = screen(&s, 80, 24);
        assert!(placed.contains("host") && placed.contains("412      edge"), "{placed}");
    }

    /// Guards the panels at 80×24 (findings: the plot's legend sat where
    /// new steps arrive; the attacks' panel showed three attacks of four
    /// with no word of the fourth; long lines were cut): the legend is the
    /// plot's title, on its border; a long attack wraps and ends on
    /// screen; attacks that do not fit say how many more there are.
    #[test]
    fn panels_say_what_does_not_fit() {
        let screen = |s: &Status| {
            let mut terminal = Terminal::new(TestBackend::new(80, 24)).unwrap();
            terminal.draw(|f| render(f, Some(s), &View::default())).unwrap();
            let buffer = terminal.backend().buffer().clone();
            (0..24).map(|y| (0..80).map(|x| buffer[(x, y)].symbol().to_owned()).collect::<String>()).collect::<Vec<_>>()
        };
        let mut s = status();
        s.attacks = vec![
            "fdi on 0->1: v + 0.3 from k = 300 until k = 500, then the link's own value again".into(),
            "replay on 3->2 of [100, 200) looping".into(),
        ];
        let lines = screen(&s);
        let legend = lines.iter().find(|l| l.contains("max |error|: TL ẽ, CPL e")).expect("the legend");
        assert!(legend.contains("┌") || legend.contains("─"), "the legend is not on the plot's border: {legend}");
        let all = lines.join("\n");
        assert!(all.contains("until k = 500") && all.contains("value again"), "the long attack is cut:\n{all}");
        s.attacks = (1..=9).map(|i| format!("attack number {i}")).collect();
        let all = screen(&s).join("\n");
        assert!(all.contains("attack number 1") && all.contains("more in `ctl status`"), "{all}");
        // Nine attacks and the alarms' line: what is not shown is counted.
        let shown = (1..=9).filter(|i| all.contains(&format!("attack number {i}"))).count();
        let hidden = 10 - shown - usize::from(all.contains("alarms: "));
        assert!(all.contains(&format!("… {hidden} more in `ctl status`")), "{all}");
    }
}
