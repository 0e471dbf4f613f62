//! The standard bAbI file format, and where a task's files live.
//!
//! A file is a sequence of numbered lines. A story starts at ID 1 and its IDs increase by one;
//! a line whose text holds a tab is a question, `question<TAB>answer<TAB>supporting IDs`, and
//! every other line is a statement of the story. A question sees the statements before it in
//! its story (questions are not part of the story, as in the authors' parser, docs/babi.md).
//! Words are lower-cased and lose a trailing `.` or `?`; an answer of several words
//! (`apple,football`, or words separated by spaces) becomes one word joined by commas
//! (Appendix E: "we simply concatenate them into single word").

use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum BabiError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Malformed {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("bAbI folder {0} does not exist (pass --babi-dir or set COMMNET_BABI_DIR)")]
    MissingDir(PathBuf),
    #[error("no bAbI folder given: pass --babi-dir DIR or set COMMNET_BABI_DIR")]
    NoDir,
    #[error("task {task}: no file `{pattern}` in {}", looked_in.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" or "))]
    MissingTask {
        task: usize,
        pattern: String,
        looked_in: Vec<PathBuf>,
    },
    #[error("{0}")]
    Invalid(String),
}

/// One question of a story.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Question {
    pub words: Vec<String>,
    pub answer: String,
    /// Supporting facts, as 0-based indices into the story's statements.
    pub supporting: Vec<usize>,
    /// Number of statements of the story before this question (its context).
    pub context: usize,
    /// 1-based line number in the file.
    pub line: usize,
}

/// One story: its statements in order and the questions asked along the way.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Story {
    pub sentences: Vec<Vec<String>>,
    pub questions: Vec<Question>,
}

/// A parsed task file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TaskFile {
    pub path: PathBuf,
    pub stories: Vec<Story>,
    /// FNV-1a hash of the file's bytes: a resumed run checks it reads the same data.
    pub hash: u64,
}

impl TaskFile {
    pub fn n_questions(&self) -> usize {
        self.stories.iter().map(|s| s.questions.len()).sum()
    }
}

/// 64-bit FNV-1a.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The tokens of a sentence: whitespace-separated, lower-cased, a trailing `.` or `?` dropped.
pub fn tokenize(text: &str) -> Vec<String> {
    text.split_whitespace()
        .map(|w| {
            let w = w.to_lowercase();
            w.strip_suffix(['.', '?']).map(str::to_string).unwrap_or(w)
        })
        .filter(|w| !w.is_empty())
        .collect()
}

/// Read and parse one task file.
pub fn read_task_file(path: &Path) -> Result<TaskFile, BabiError> {
    let bytes = std::fs::read(path).map_err(|source| BabiError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let text = String::from_utf8(bytes).map_err(|e| BabiError::Malformed {
        path: path.to_path_buf(),
        line: 1 + e.as_bytes()[..e.utf8_error().valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count(),
        message: "not UTF-8 text".into(),
    })?;
    let stories = parse(&text).map_err(|(line, message)| BabiError::Malformed {
        path: path.to_path_buf(),
        line,
        message,
    })?;
    Ok(TaskFile {
        path: path.to_path_buf(),
        stories,
        hash: fnv1a(text.as_bytes()),
    })
}

/// Parse the text of a task file; an error is (1-based line, message).
pub fn parse(text: &str) -> Result<Vec<Story>, (usize, String)> {
    let mut stories: Vec<Story> = Vec::new();
    let mut prev_id = 0usize;
    // Statement index of each line ID of the current story (None for a question line).
    let mut line_of_id: Vec<Option<usize>> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let raw = raw.trim_end_matches('\r');
        if raw.trim().is_empty() {
            continue;
        }
        let (id, rest) = raw
            .trim_start()
            .split_once(' ')
            .ok_or((line, format!("expected `ID text`, got `{raw}`")))?;
        let id: usize = id.parse().map_err(|_| {
            (
                line,
                format!("`{id}` is not a line ID (a positive integer)"),
            )
        })?;
        if id == 1 {
            stories.push(Story::default());
            line_of_id.clear();
        } else if id != prev_id + 1 || stories.is_empty() {
            return Err((
                line,
                if stories.is_empty() {
                    format!("the first story must start at ID 1, not {id}")
                } else {
                    format!(
                        "ID {id} follows ID {prev_id} (expected {} or 1)",
                        prev_id + 1
                    )
                },
            ));
        }
        prev_id = id;
        let story = stories.last_mut().expect("pushed at ID 1");
        if let Some((q, tail)) = rest.split_once('\t') {
            let mut fields = tail.split('\t');
            let answer_field = fields.next().unwrap_or("").trim();
            let support_field = fields.next().unwrap_or("").trim();
            if let Some(extra) = fields.find(|f| !f.trim().is_empty()) {
                return Err((line, format!("unexpected extra field `{extra}`")));
            }
            let words = tokenize(q);
            if words.is_empty() {
                return Err((line, "empty question".into()));
            }
            let answer = answer_field
                .split([' ', ','])
                .filter(|w| !w.is_empty())
                .map(str::to_lowercase)
                .collect::<Vec<_>>()
                .join(",");
            if answer.is_empty() {
                return Err((line, "question without an answer".into()));
            }
            let mut supporting = Vec::new();
            for s in support_field.split_whitespace() {
                let sid: usize = s
                    .parse()
                    .map_err(|_| (line, format!("supporting fact `{s}` is not a line ID")))?;
                match line_of_id.get(sid.wrapping_sub(1)) {
                    Some(Some(k)) if sid < id => supporting.push(*k),
                    Some(None) if sid < id => {
                        return Err((
                            line,
                            format!("supporting fact {sid} is a question, not a statement"),
                        ));
                    }
                    _ => {
                        return Err((
                            line,
                            format!("supporting fact {sid} is not an earlier line of this story"),
                        ));
                    }
                }
            }
            story.questions.push(Question {
                words,
                answer,
                supporting,
                context: story.sentences.len(),
                line,
            });
            line_of_id.push(None);
        } else {
            if rest.contains('?') {
                return Err((
                    line,
                    "a question needs `<TAB>answer<TAB>supporting IDs`".into(),
                ));
            }
            let words = tokenize(rest);
            if words.is_empty() {
                return Err((line, "empty sentence".into()));
            }
            line_of_id.push(Some(story.sentences.len()));
            story.sentences.push(words);
        }
    }
    Ok(stories)
}

/// The train and test files of one task, with the folder each came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TaskPaths {
    pub task: usize,
    pub train: PathBuf,
    pub test: PathBuf,
}

/// Locate task `task`'s files under `dir`, either directly (the older 1.x layout and the authors'
/// `data/` folder: `qaN_*_train.txt` in the named folder) or in its `set` subfolder (the v1.2
/// tarball's root, with `en/`, `en-10k/`, ...). A training file missing from the chosen folder
/// is taken from the `fallback` subfolder when one is given (v1.2's `en-10k/` lacks task 3's in
/// some copies: its `en/` file is the first 1,000 questions of it).
pub fn find_task(
    dir: &Path,
    set: &str,
    fallback: Option<&str>,
    task: usize,
) -> Result<TaskPaths, BabiError> {
    if !dir.is_dir() {
        return Err(BabiError::MissingDir(dir.to_path_buf()));
    }
    let main = if dir.join(set).is_dir() {
        dir.join(set)
    } else {
        dir.to_path_buf()
    };
    let find = |folder: &Path, kind: &str| -> Option<PathBuf> {
        let prefix = format!("qa{task}_");
        let suffix = format!("_{kind}.txt");
        let mut hits: Vec<PathBuf> = std::fs::read_dir(folder)
            .ok()?
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with(&prefix) && n.ends_with(&suffix))
            })
            .collect();
        hits.sort();
        hits.into_iter().next()
    };
    let missing = |kind: &str, looked_in: Vec<PathBuf>| BabiError::MissingTask {
        task,
        pattern: format!("qa{task}_*_{kind}.txt"),
        looked_in,
    };
    let test = find(&main, "test").ok_or_else(|| missing("test", vec![main.clone()]))?;
    let train = match find(&main, "train") {
        Some(p) => p,
        None => {
            let fb = fallback.map(|f| dir.join(f)).filter(|f| f.is_dir());
            match fb.as_deref().and_then(|f| find(f, "train")) {
                Some(p) => p,
                None => {
                    let mut looked = vec![main.clone()];
                    looked.extend(fb);
                    return Err(missing("train", looked));
                }
            }
        }
    };
    Ok(TaskPaths { task, train, test })
}
