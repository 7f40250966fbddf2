//! Reading lines (capped) and answering them: standard input/output, or one session per TCP
//! connection (tokio).

use crate::ServeError;
use crate::checkpoint;
use crate::protocol::error_reply;
use crate::session::{Session, Template};
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::sync::Arc;

/// How a served session keeps checkpoints.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CheckpointPolicy {
    /// Write a checkpoint after every this many messages.
    pub every: Option<u64>,
    /// Where (`--checkpoint`, else the `--restore` file).
    pub path: Option<PathBuf>,
    /// Restore this checkpoint before the first message.
    pub restore: Option<PathBuf>,
}

/// One line read with a cap.
#[derive(Clone, Debug)]
pub enum Line {
    /// The stream ended.
    End,
    /// A line (without its newline).
    Text(String),
    /// A line longer than the cap (skipped to its end), or not UTF-8.
    Bad(String),
    /// A panorama message the queue dropped for a newer one (its id).
    Dropped(String),
}

/// Reads the next line of `r`, keeping at most `cap` bytes of it.
pub fn read_line(r: &mut impl BufRead, cap: usize) -> std::io::Result<Line> {
    let mut buf = Vec::new();
    let mut total = 0usize;
    let mut any = false;
    loop {
        let chunk = r.fill_buf()?;
        if chunk.is_empty() {
            if !any {
                return Ok(Line::End);
            }
            break;
        }
        any = true;
        let (part, done) = match chunk.iter().position(|&b| b == b'\n') {
            Some(i) => (&chunk[..i], Some(i + 1)),
            None => (chunk, None),
        };
        total += part.len();
        if buf.len() < cap + 1 {
            let room = (cap + 1 - buf.len()).min(part.len());
            buf.extend_from_slice(&part[..room]);
        }
        let used = done.unwrap_or(chunk.len());
        r.consume(used);
        if done.is_some() {
            break;
        }
    }
    if total > cap {
        return Ok(Line::Bad(format!(
            "a line of {total} bytes, more than the {cap} a message may have (--max-line-bytes)"
        )));
    }
    match String::from_utf8(buf) {
        Ok(s) => Ok(Line::Text(s)),
        Err(_) => Ok(Line::Bad("a line that is not UTF-8 text".into())),
    }
}

/// A new session of `template`, restored from the policy's checkpoint when it names one.
pub fn open_session(
    template: &Arc<Template>,
    policy: &CheckpointPolicy,
) -> Result<Session, ServeError> {
    let mut s = Session::new(template.clone())?;
    if let Some(p) = &policy.restore {
        checkpoint::restore(&mut s, p)?;
        eprintln!(
            "serve: restored {} after message {} ({} observations)",
            p.display(),
            s.messages(),
            s.localizer().observations()
        );
    }
    Ok(s)
}

/// Lines read but not yet handled, at most (the reader waits beyond it: odometry and other
/// messages are never dropped).
pub const QUEUE_LINES: usize = 1024;

/// The input queue between the reader and the session, with its policy: **the newest
/// panorama wins** — a `panorama` message that arrives while an older one still waits
/// replaces it (the older is answered with an error saying it was dropped), because a robot
/// wants the freshest picture read when pictures come faster than the extractor reads them;
/// every other message is kept, in order.
#[derive(Default)]
struct Queue {
    /// Each waiting line with its panorama id when it is a `panorama` message (parsed once,
    /// by the reader).
    lines: std::collections::VecDeque<(Line, Option<String>)>,
    ended: bool,
}

/// Whether `text` is a `panorama` message, and its id.
fn panorama_id(text: &str) -> Option<String> {
    if !text.contains("panorama") {
        return None;
    }
    let v: serde_json::Value = serde_json::from_str(text).ok()?;
    (v["type"] == "panorama").then(|| v["id"].as_str().unwrap_or("?").to_owned())
}

/// Serves one session over `input`/`output` until the input ends: a reader thread fills the
/// input queue (its policy: the newest panorama wins, see `QUEUE_LINES`), every line is answered in order,
/// a checkpoint is written after every `policy.every` messages.
pub fn serve_lines<R: BufRead + Send>(
    session: &mut Session,
    input: R,
    output: &mut impl Write,
    policy: &CheckpointPolicy,
) -> Result<(), ServeError> {
    let cap = session.template().limits.max_line_bytes;
    let queue = std::sync::Mutex::new(Queue::default());
    let changed = std::sync::Condvar::new();
    std::thread::scope(|scope| {
        scope.spawn(|| read_into(input, cap, &queue, &changed));
        let result = answer_from(session, &queue, &changed, output, policy);
        if result.is_err() {
            // The reader may be waiting for room: let it finish.
            if let Ok(mut q) = queue.lock() {
                q.ended = true;
                q.lines.clear();
            }
            changed.notify_all();
        }
        result
    })
}

/// The reader's side of [`serve_lines`].
fn read_into<R: BufRead>(
    mut input: R,
    cap: usize,
    queue: &std::sync::Mutex<Queue>,
    changed: &std::sync::Condvar,
) {
    loop {
        let line = read_line(&mut input, cap).unwrap_or(Line::End);
        let panorama = match &line {
            Line::Text(t) => panorama_id(t),
            _ => None,
        };
        let Ok(mut q) = queue.lock() else { return };
        while q.lines.len() >= QUEUE_LINES && !q.ended {
            q = match changed.wait(q) {
                Ok(q) => q,
                Err(_) => return,
            };
        }
        if q.ended {
            return;
        }
        let end = matches!(line, Line::End);
        // The newest panorama wins over an older one still waiting.
        if panorama.is_some()
            && let Some(older) = q.lines.iter_mut().rev().find(|l| l.1.is_some())
            && let Some(id) = older.1.take()
        {
            older.0 = Line::Dropped(id);
        }
        q.lines.push_back((line, panorama));
        drop(q);
        changed.notify_all();
        if end {
            return;
        }
    }
}

/// The session's side of [`serve_lines`].
fn answer_from(
    session: &mut Session,
    queue: &std::sync::Mutex<Queue>,
    changed: &std::sync::Condvar,
    output: &mut impl Write,
    policy: &CheckpointPolicy,
) -> Result<(), ServeError> {
    let io = |e: std::io::Error| ServeError::Io(e.to_string());
    let poisoned = || ServeError::Io("the input queue's lock was poisoned".into());
    loop {
        let line = {
            let mut q = queue.lock().map_err(|_| poisoned())?;
            while q.lines.is_empty() {
                q = changed.wait(q).map_err(|_| poisoned())?;
            }
            let l = q.lines.pop_front().map(|l| l.0);
            drop(q);
            changed.notify_all();
            l
        };
        let mut replies = match line {
            None | Some(Line::End) => return Ok(()),
            Some(Line::Bad(why)) => vec![error_reply(why)],
            Some(Line::Dropped(id)) => vec![error_reply(format!(
                "panorama `{id}` dropped: a newer panorama arrived before it was read (the newest panorama wins)"
            ))],
            Some(Line::Text(t)) => {
                let before = session.messages();
                let mut r = session.handle_line(&t);
                if let (Some(n), Some(p)) = (
                    policy.every,
                    policy.path.as_ref().or(policy.restore.as_ref()),
                ) && session.messages() != before
                    && n > 0
                    && session.messages().is_multiple_of(n)
                    && let Err(e) = checkpoint::write(session, p)
                {
                    // A failed periodic checkpoint is reported; the session goes on.
                    r.push(error_reply(e.to_string()));
                }
                r
            }
        };
        for r in replies.drain(..) {
            writeln!(output, "{r}").map_err(io)?;
        }
        output.flush().map_err(io)?;
    }
}

/// Serves every TCP connection to `addr` with its own session (tokio; each connection's
/// messages are handled in order on a blocking thread). Runs until the process ends.
pub fn serve_tcp(
    template: Arc<Template>,
    addr: &str,
    policy: CheckpointPolicy,
) -> Result<(), ServeError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| ServeError::Io(e.to_string()))?;
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .map_err(|e| ServeError::Io(format!("cannot listen on {addr}: {e}")))?;
        let local = listener
            .local_addr()
            .map_err(|e| ServeError::Io(e.to_string()))?;
        eprintln!("serve: listening on {local}");
        loop {
            let (stream, peer) = match listener.accept().await {
                Ok(c) => c,
                Err(e) => {
                    eprintln!("serve: accept failed: {e}");
                    continue;
                }
            };
            let template = template.clone();
            // Periodic checkpoints belong to one session (the binary refuses them with
            // --listen); every connection starts from the restored checkpoint, if any.
            let policy = CheckpointPolicy {
                every: None,
                path: None,
                restore: policy.restore.clone(),
            };
            tokio::task::spawn_blocking(move || {
                let std_stream = match stream.into_std() {
                    Ok(s) => s,
                    Err(e) => return eprintln!("serve: {peer}: {e}"),
                };
                let _ = std_stream.set_nonblocking(false);
                let result = (|| -> Result<(), ServeError> {
                    let mut session = open_session(&template, &policy)?;
                    let mut reader = std::io::BufReader::new(
                        std_stream
                            .try_clone()
                            .map_err(|e| ServeError::Io(e.to_string()))?,
                    );
                    let mut writer = std::io::BufWriter::new(std_stream);
                    serve_lines(&mut session, &mut reader, &mut writer, &policy)
                })();
                if let Err(e) = result {
                    eprintln!("serve: {peer}: {e}");
                }
            });
        }
    })
}
