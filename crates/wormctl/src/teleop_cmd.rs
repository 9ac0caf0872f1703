//! `wormctl teleop`: drive a running `wormd` by hand in a terminal UI (ratatui + crossterm),
//! over iceoryx2. Every command carries this process's session id, so the daemon's heartbeat
//! guard vents what the session held when it falls silent (killed, terminal closed); a
//! heartbeat goes out every 100 ms. Redraws at 50 Hz.

use crate::ops_cmd::{REPLY_TIMEOUT, Target, ipc_error, segment_names};
use anyhow::Result;
use clap::Args;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Gauge, Paragraph};
use softworm_ipc::{Client, Command, CommandKind, WormState, flags};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// `wormctl teleop`.
#[derive(Debug, Args)]
pub struct TeleopArgs {
    /// Pressure step of one key press (kPa).
    #[arg(long, default_value_t = 5.0)]
    step_kpa: f64,
    /// Redraws per second (at least 20).
    #[arg(long, default_value_t = 50.0)]
    fps: f64,
    #[command(flatten)]
    target: Target,
}

const HEARTBEAT: Duration = Duration::from_millis(100);
const EVENTS_KEPT: usize = 32;

/// What the screen shows besides the state.
struct App {
    names: Vec<String>,
    selected: usize,
    step_pa: f64,
    session: u64,
    /// The last answer: accepted, and in words.
    last: (bool, String),
    events: VecDeque<String>,
    /// Per segment: the target this session asked for, and when (the state's set-point ramps
    /// towards it, so it cannot serve as the base of the next step).
    targets: Vec<Option<(f64, Instant)>>,
    link_ok: bool,
    quit: bool,
}

/// Runs the UI until `q` (which vents what this session held) or Ctrl-C.
pub fn run(a: TeleopArgs) -> Result<()> {
    if !(a.step_kpa.is_finite() && a.step_kpa > 0.0 && a.step_kpa <= 50.0) {
        return Err(crate::error::bad_input(format!(
            "--step-kpa must be above 0 and at most 50, got {}",
            a.step_kpa
        )));
    }
    if !(a.fps.is_finite() && (20.0..=200.0).contains(&a.fps)) {
        return Err(crate::error::bad_input(format!(
            "--fps must be 20 to 200, got {}",
            a.fps
        )));
    }
    let mut client = Client::with_events(&a.target.prefix).map_err(ipc_error)?;
    let names = segment_names(&mut client)?;
    let started = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_nanos() as u64);
    // Unique per process and start; never 0 (0 means "unguarded").
    let session = ((std::process::id() as u64) << 32) ^ (started & 0xffff_ffff) | 1;
    let mut app = App {
        names: names.clone(),
        selected: 0,
        step_pa: a.step_kpa * 1e3,
        session,
        last: (true, "connected".into()),
        events: VecDeque::new(),
        targets: vec![None; names.len()],
        link_ok: true,
        quit: false,
    };
    let mut term = ratatui::init();
    let r = ui_loop(
        &mut term,
        &mut client,
        &mut app,
        Duration::from_secs_f64(1.0 / a.fps),
        &a.target.prefix,
    );
    ratatui::restore();
    r
}

/// A heartbeat not answered this soon counts as lost (the screen must stay live).
const HEARTBEAT_REPLY: Duration = Duration::from_millis(250);
/// How often teleop tries to reach a daemon that stopped answering.
const RECONNECT_EVERY: Duration = Duration::from_secs(1);

fn ui_loop(
    term: &mut ratatui::DefaultTerminal,
    client: &mut Client,
    app: &mut App,
    frame: Duration,
    prefix: &str,
) -> Result<()> {
    let mut last_beat = Instant::now() - HEARTBEAT;
    let mut last_reconnect = Instant::now();
    let mut next_draw = Instant::now();
    while !app.quit {
        if last_beat.elapsed() >= HEARTBEAT {
            last_beat = Instant::now();
            let beat = Command::new(CommandKind::Heartbeat).in_session(app.session);
            app.link_ok = client.command(beat, HEARTBEAT_REPLY).is_ok();
            // The daemon's iceoryx2 relay restarted (or the daemon did): the services are new,
            // reach them again. What this session held was vented by the daemon's guard.
            if !app.link_ok && last_reconnect.elapsed() >= RECONNECT_EVERY {
                last_reconnect = Instant::now();
                if let Ok(c) = Client::with_events(prefix) {
                    *client = c;
                    app.events
                        .push_front("reconnected to wormd (its services were restarted)".into());
                    app.events.truncate(EVENTS_KEPT);
                }
            }
        }
        for e in client.events() {
            app.events.push_front(e.text());
            app.events.truncate(EVENTS_KEPT);
        }
        let state = client.latest();
        forget_vented(app, state.as_ref());
        if Instant::now() >= next_draw {
            next_draw = Instant::now() + frame;
            term.draw(|f| draw(f, app, state.as_ref()))?;
        }
        let wait = next_draw.saturating_duration_since(Instant::now());
        if event::poll(wait.min(HEARTBEAT))?
            && let Event::Key(k) = event::read()?
            && k.kind == KeyEventKind::Press
        {
            let ctrl_c =
                k.modifiers.contains(KeyModifiers::CONTROL) && k.code == KeyCode::Char('c');
            on_key(
                client,
                app,
                state.as_ref(),
                if ctrl_c { KeyCode::Char('q') } else { k.code },
            );
        }
    }
    Ok(())
}

/// A segment the daemon shows vented (by us, a fault, the guard) has no target any more,
/// unless we asked for one a moment ago and the state has not caught up.
fn forget_vented(app: &mut App, s: Option<&WormState>) {
    let Some(s) = s else { return };
    for (t, g) in app.targets.iter_mut().zip(s.segments()) {
        if g.vented != 0 && t.is_some_and(|(_, at)| at.elapsed() > Duration::from_millis(300)) {
            *t = None;
        }
    }
}

/// Sends a command; true when accepted.
fn send(client: &mut Client, app: &mut App, cmd: Command) -> bool {
    match client.command(cmd.in_session(app.session), REPLY_TIMEOUT) {
        Ok(r) => {
            let ok = r.is_ok();
            app.last = (
                r.is_ok(),
                if r.is_ok() {
                    r.message()
                } else {
                    format!("refused: {}", r.message())
                },
            );
            ok
        }
        Err(e) => {
            app.last = (false, ipc_error(e).to_string());
            false
        }
    }
}

fn on_key(client: &mut Client, app: &mut App, s: Option<&WormState>, key: KeyCode) {
    let n = app.names.len().max(1);
    match key {
        KeyCode::Char('q') | KeyCode::Esc => {
            // Leaving hands everything back vented rather than waiting for the guard.
            send(client, app, Command::new(CommandKind::Vent));
            app.quit = true;
        }
        KeyCode::Char(c @ '1'..='8') => {
            let i = c as usize - '1' as usize;
            if i < app.names.len() {
                app.selected = i;
            }
        }
        KeyCode::Tab | KeyCode::Right => app.selected = (app.selected + 1) % n,
        KeyCode::BackTab | KeyCode::Left => app.selected = (app.selected + n - 1) % n,
        KeyCode::Up
        | KeyCode::Char('+')
        | KeyCode::Char('=')
        | KeyCode::Down
        | KeyCode::Char('-') => {
            let up = matches!(key, KeyCode::Up | KeyCode::Char('+') | KeyCode::Char('='));
            let i = app.selected;
            let now = app.targets.get(i).copied().flatten().map_or_else(
                || {
                    s.and_then(|s| s.segments().get(i).copied())
                        .map_or(0.0, |g| if g.vented != 0 { 0.0 } else { g.setpoint_pa })
                },
                |(t, _)| t,
            );
            // Steps land on multiples of the step, so a press always means "one notch".
            let notch = (now / app.step_pa).round();
            let target = ((if up { notch + 1.0 } else { notch - 1.0 }) * app.step_pa).max(0.0);
            let cmd = if target <= 0.0 {
                Command {
                    segment: i as u32,
                    ..Command::new(CommandKind::VentSegment)
                }
            } else {
                Command::set_pressure(i as u32, target)
            };
            if send(client, app, cmd)
                && let Some(t) = app.targets.get_mut(i)
            {
                *t = (target > 0.0).then(|| (target, Instant::now()));
            }
        }
        KeyCode::Char('v') => {
            let i = app.selected;
            if send(
                client,
                app,
                Command {
                    segment: i as u32,
                    ..Command::new(CommandKind::VentSegment)
                },
            ) && let Some(t) = app.targets.get_mut(i)
            {
                *t = None;
            }
        }
        KeyCode::Char(' ') => {
            let vented = send(client, app, Command::new(CommandKind::Vent));
            if vented {
                app.targets.iter_mut().for_each(|t| *t = None);
            }
        }
        KeyCode::Char('n') => {
            send(client, app, Command::new(CommandKind::Step));
        }
        KeyCode::Char('c') => {
            send(client, app, Command::new(CommandKind::Crawl));
        }
        KeyCode::Char('p') => {
            let paused = s.is_some_and(|s| s.mode() == "paused");
            let kind = if paused {
                CommandKind::Resume
            } else {
                CommandKind::Pause
            };
            send(client, app, Command::new(kind));
        }
        KeyCode::Char('s') => {
            send(client, app, Command::new(CommandKind::Stop));
        }
        KeyCode::Char('x') => {
            send(client, app, Command::new(CommandKind::Cancel));
        }
        KeyCode::Char('i') => {
            let cmd = Command {
                value: f64::NAN,
                value2: f64::NAN,
                ..Command::new(CommandKind::Insert)
            };
            send(client, app, cmd);
        }
        KeyCode::Char('f') => {
            send(client, app, Command::new(CommandKind::ClearFaults));
        }
        KeyCode::Char('a') => {
            // Configure (if needed) and activate: the bench's first step.
            for id in [1, 3] {
                send(
                    client,
                    app,
                    Command {
                        count: id,
                        ..Command::new(CommandKind::Lifecycle)
                    },
                );
            }
        }
        _ => {}
    }
}

fn kpa(pa: f64) -> String {
    if pa.is_finite() {
        format!("{:5.1}", pa / 1e3)
    } else {
        "  -- ".into()
    }
}

fn draw(f: &mut ratatui::Frame, app: &App, s: Option<&WormState>) {
    let area = f.area();
    let segs = app.names.len() as u16;
    let [head, seg_area, gait, fault, ev, status, keys] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(segs * 2 + 2),
        Constraint::Length(1),
        Constraint::Length(1),
        Constraint::Min(3),
        Constraint::Length(1),
        Constraint::Length(2),
    ])
    .areas(area);
    let Some(s) = s else {
        f.render_widget(
            Paragraph::new("waiting for wormd's state ... (q quits)"),
            head,
        );
        return;
    };
    let life = s.lifecycle().map_or("unknown", |l| l.label());
    let link = if !app.link_ok {
        "wormd not answering".to_string()
    } else if s.has(flags::LINK_CONNECTED) {
        "rig connected".to_string()
    } else {
        format!("rig: {}", s.link())
    };
    f.render_widget(
        Paragraph::new(Line::from(vec![
            Span::styled(
                "softworm teleop ",
                Style::new().add_modifier(Modifier::BOLD),
            ),
            Span::raw(format!("{life} | mode {} | {link}", s.mode())),
        ])),
        head,
    );
    let block = Block::default()
        .borders(Borders::ALL)
        .title(" segments (measured / target kPa) ");
    let inner = block.inner(seg_area);
    f.render_widget(block, seg_area);
    for (i, g) in s.segments().iter().enumerate() {
        let y = inner.y + (i as u16) * 2;
        if y + 1 >= inner.y + inner.height {
            break;
        }
        let mark = if i == app.selected { ">" } else { " " };
        let name = app.names.get(i).map_or("?", String::as_str);
        let text = format!(
            "{mark}{} {name:<12} {} / {} kPa  lim {:3.0}  str {:.3}  dia {:4.1}mm  tw {:5.1}d {}",
            i + 1,
            kpa(g.pressure_pa),
            kpa(if g.vented != 0 { 0.0 } else { g.setpoint_pa }),
            g.max_pressure_pa / 1e3,
            g.stretch,
            g.diameter_m * 1e3,
            g.twist_rad.to_degrees(),
            if g.contact != 0 { "C" } else { " " },
        );
        let style = if i == app.selected {
            Style::new().add_modifier(Modifier::BOLD)
        } else {
            Style::new()
        };
        f.render_widget(
            Paragraph::new(Span::styled(text, style)),
            Rect::new(inner.x, y, inner.width, 1),
        );
        let ratio = if g.max_pressure_pa > 0.0 && g.pressure_pa.is_finite() {
            (g.pressure_pa / g.max_pressure_pa).clamp(0.0, 1.0)
        } else {
            0.0
        };
        f.render_widget(
            Gauge::default()
                .gauge_style(Style::new().fg(if g.contact != 0 {
                    Color::Green
                } else {
                    Color::Cyan
                }))
                .ratio(ratio)
                .label(format!("{:.0}% of limit", ratio * 100.0)),
            Rect::new(inner.x + 3, y + 1, inner.width.saturating_sub(3), 1),
        );
    }
    f.render_widget(
        Paragraph::new(format!(
            "stage {} | dist {:.1} mm | cycles {} | goal {} | tip {} | in {}",
            s.stage(),
            s.distance_m * 1e3,
            s.cycles,
            if s.has(flags::GOAL_RUNNING) {
                s.goal_id.to_string()
            } else {
                "-".into()
            },
            if s.has(flags::TIP_CONTACT) {
                "touch"
            } else {
                "free"
            },
            if s.has(flags::INSERTED) { "yes" } else { "no" },
        )),
        gait,
    );
    let fault_text = s.fault();
    f.render_widget(
        Paragraph::new(if fault_text.is_empty() {
            Span::raw("faults: none")
        } else {
            Span::styled(format!("FAULT: {fault_text}"), Style::new().fg(Color::Red))
        }),
        fault,
    );
    let evb = Block::default().borders(Borders::TOP).title(" events ");
    let evi = evb.inner(ev);
    f.render_widget(evb, ev);
    let lines: Vec<Line> = app
        .events
        .iter()
        .take(evi.height as usize)
        .map(|e| Line::raw(e.clone()))
        .collect();
    f.render_widget(Paragraph::new(lines), evi);
    f.render_widget(
        Paragraph::new(Span::styled(
            app.last.1.clone(),
            Style::new().fg(if app.last.0 { Color::Reset } else { Color::Red }),
        )),
        status,
    );
    f.render_widget(
        Paragraph::new(vec![
            Line::raw(format!(
                "1-{}/tab:select  up/+ down/-:target +-{:.0} kPa  v:vent it  SPACE:vent all",
                app.names.len(),
                app.step_pa / 1e3
            )),
            Line::raw(
                "n:step c:crawl p:pause/resume s:stop x:cancel i:insert a:activate f:clear q:quit",
            ),
        ]),
        keys,
    );
}
