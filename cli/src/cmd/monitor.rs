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
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, List, ListItem, Paragraph, Row, Table};
use twinlayer_bus::control::{Answer, Command, Status};
use twinlayer_core::live::Change;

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

/// Draws one frame for `status` (`None`: not known yet).
pub fn render(frame: &mut Frame<'_>, status: Option<&Status>, view: &View) {
    let area = frame.area();
    let rows =
        Layout::vertical([Constraint::Length(3), Constraint::Min(8), Constraint::Length(10), Constraint::Length(3)])
            .split(area);
    let Some(s) = status else {
        frame.render_widget(
            Paragraph::new(format!("waiting for the run's status… {}", view.note))
                .block(Block::default().borders(Borders::ALL).title(" twinlayer monitor ")),
            area,
        );
        return;
    };
    let pace = s.rate.map_or("as fast as it goes".to_owned(), |hz| format!("{hz} steps/s"));
    let state = if s.paused { "PAUSED" } else { "running" };
    let header = Line::from(vec![
        Span::styled(format!("step {} / {}", s.step, s.steps), Style::default().add_modifier(Modifier::BOLD)),
        Span::raw(format!(
            "   {state}   pace {pace} (measured {:.1})   window {}   epoch {}",
            s.measured_rate, s.window, s.epoch
        )),
    ]);
    frame.render_widget(
        Paragraph::new(header).block(Block::default().borders(Borders::ALL).title(format!(
            " twinlayer monitor — {} ({}) ",
            s.scenario,
            folder_name(&s.folder)
        ))),
        rows[0],
    );

    let middle = Layout::horizontal([Constraint::Length(44), Constraint::Min(30)]).split(rows[1]);
    let members: Vec<Row> = s
        .members
        .iter()
        .map(|m| {
            Row::new(vec![m.member.clone(), m.pid.to_string(), m.incarnation.to_string(), m.last_step.to_string()])
        })
        .collect();
    frame.render_widget(
        Table::new(
            members,
            [Constraint::Length(10), Constraint::Length(8), Constraint::Length(5), Constraint::Length(9)],
        )
        .header(
            Row::new(vec!["member", "pid", "inc", "last step"]).style(Style::default().add_modifier(Modifier::BOLD)),
        )
        .block(Block::default().borders(Borders::ALL).title(" members ")),
        middle[0],
    );
    render_errors(frame, s, middle[1]);

    let bottom = Layout::horizontal([Constraint::Percentage(45), Constraint::Percentage(55)]).split(rows[2]);
    let mut attacks: Vec<ListItem> = s.attacks.iter().map(|a| ListItem::new(a.as_str())).collect();
    attacks.extend(s.pending.iter().map(|p| ListItem::new(format!("pending: {p}"))));
    if attacks.is_empty() {
        attacks.push(ListItem::new("none"));
    }
    frame.render_widget(List::new(attacks).block(Block::default().borders(Borders::ALL).title(" attacks ")), bottom[0]);
    let events: Vec<ListItem> = s.events.iter().map(|e| ListItem::new(e.as_str())).collect();
    frame.render_widget(
        List::new(events).block(Block::default().borders(Borders::ALL).title(" last events ")),
        bottom[1],
    );
    let help = format!("p pause  r resume  d DoS on every link (20 steps)  s stop DoS  q quit   {}", view.note);
    frame.render_widget(Paragraph::new(help).block(Block::default().borders(Borders::ALL)), rows[3]);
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
    if !tl.is_empty() {
        datasets.push(line("TL max |ẽ|", Color::Cyan, &tl));
    }
    datasets.push(line("CPL max |e|", Color::Yellow, &cpl));
    let chart = Chart::new(datasets)
        .hidden_legend_constraints((Constraint::Ratio(1, 2), Constraint::Ratio(1, 2)))
        .block(Block::default().borders(Borders::ALL).title(" tracking errors, max over followers "))
        .x_axis(Axis::default().title("k").bounds([x0, x1]).labels([format!("{x0:.0}"), format!("{x1:.0}")]))
        .y_axis(Axis::default().bounds([0.0, top]).labels(["0".to_owned(), format!("{top:.2}")]));
    frame.render_widget(chart, area);
}

/// Runs the monitor until `q` (or Esc), or until the run ends.
pub fn run(args: &MonitorArgs) -> anyhow::Result<Exit> {
    let run = crate::cmd::ctl::find(args.run.as_deref())?;
    let pid = run.pid;
    let session = crate::cmd::ctl::Session::open(run, &format!("monitor-{}", std::process::id()))?;
    let call = |c: &Command| -> Result<Answer, String> {
        session.request(c, Duration::from_secs(2)).map_err(|e| format!("{e:#}"))?.map_err(|r| r.to_string())
    };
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
                Ok(Answer::Status(s)) => status = Some(s),
                Ok(_) => {}
                Err(e) => {
                    if !twinlayer_bus::registry::alive(pid) {
                        break Ok(format!(
                            "the run ended (last seen at step {})",
                            status.as_ref().map_or(0, |s| s.step)
                        ));
                    }
                    view.note = format!("status: {e}");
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
                Err(e) => format!("{command}: refused: {e}"),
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
    use twinlayer_bus::control::MemberStatus;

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
            "agent-2    140      1     412",
            "DoS on every link until k = 430",
            "398: agent-2 killed by ctl",
            "TL max |ẽ|",
            "CPL max |e|",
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
}
