//! `tui`: the workbench in the terminal (ratatui + crossterm). Depends on everything; nothing
//! depends on it. Training runs on its own threads ([`worker`]); the UI renders owned snapshots
//! and never blocks on training.

pub mod analysis_view;
pub mod app;
pub mod browse;
pub mod eta;
pub mod mouse;
pub mod player;
pub mod story_view;
pub mod theme;
pub mod ui;
pub mod worker;

use app::App;
use ratatui::crossterm::event::{
    self, DisableMouseCapture, EnableMouseCapture, Event, KeyEventKind,
};
use ratatui::crossterm::execute;
use std::time::{Duration, Instant};

/// Run the workbench until the user quits. The terminal is restored on exit and on panic
/// (`ratatui::init` installs the panic hook; mouse capture is released before it runs).
pub fn run(mut app: App) -> std::io::Result<()> {
    let mut terminal = ratatui::init();
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let _ = execute!(std::io::stdout(), DisableMouseCapture);
        hook(info);
    }));
    execute!(std::io::stdout(), EnableMouseCapture)?;
    let res = event_loop(&mut terminal, &mut app);
    app.quit();
    let _ = execute!(std::io::stdout(), DisableMouseCapture);
    ratatui::restore();
    res
}

fn event_loop(terminal: &mut ratatui::DefaultTerminal, app: &mut App) -> std::io::Result<()> {
    let tick = Duration::from_millis(100);
    let mut last_tick = Instant::now();
    let mut frames = 0u32;
    let mut fps_window = Instant::now();
    while app.running {
        app.poll_worker();
        app.now = Instant::now();
        app.term_height = terminal.size()?.height;
        terminal.draw(|f| ui::render(app, f))?;
        frames += 1;
        if fps_window.elapsed() >= Duration::from_secs(1) {
            app.fps = frames as f64 / fps_window.elapsed().as_secs_f64();
            frames = 0;
            fps_window = Instant::now();
        }
        // Redraw at least every 40 ms (25 fps) while waiting for keys.
        if event::poll(Duration::from_millis(40))? {
            match event::read()? {
                Event::Key(k) if k.kind == KeyEventKind::Press => app.on_key(k),
                Event::Mouse(m) => app.on_mouse(m),
                Event::Resize(_, _) => {}
                _ => {}
            }
        }
        if last_tick.elapsed() >= tick {
            app.on_tick();
            last_tick = Instant::now();
        }
    }
    Ok(())
}
