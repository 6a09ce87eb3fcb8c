//! BVH reading and writing: text ↔ [`Motion`] (file units, degrees, file axes).
//!
//! This is the project's own reader and writer, not the `bvh_anim` crate: that crate rejects files
//! whose `Frames:` count differs from the rows present, stores values as f32, and its write → read
//! is not exact. Here every value is parsed and kept as f64, and write → read reproduces the
//! hierarchy, names, offsets, End Sites, channel lists, frame count and frame time exactly
//! (channel values to the 6 printed decimals).
//!
//! Reader (MOTION.md §8): tokens are split on any ASCII whitespace (`\r` included); joint names are
//! the rest of their line, verbatim; only the token pair `End Site` opens an End Site; channels
//! are parsed by name, in any number and order; `*scale` channels are accepted and ignored (with a
//! warning when ≠ 1); a `Frames:` count that differs from the rows present is a [`Warning`]
//! (an error with [`ReadOptions::strict`]); every row must hold exactly Σn values. Malformed input
//! gives [`Error::Bvh`] with the 1-based line number, never a panic.
//!
//! Writer (MOTION.md §9): LF line endings, TAB indentation, channel values with 6 fixed decimals,
//! offsets with 6 decimals unless that would change them (then the shortest exact form), and the
//! frame time with at least 8 significant digits and exactly as stored.

use crate::error::{Error, Result};
use crate::motion::{Frames, Motion};
use crate::skeleton::{Channel, Joint, Skeleton};
use glam::DVec3;
use std::fmt;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Options of the BVH reader.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Treat a `Frames:` count that differs from the rows present as an error instead of a
    /// warning.
    pub strict: bool,
}

/// A non-fatal problem found while reading or converting a file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Warning {
    /// 1-based line number, when the problem is tied to one line.
    pub line: Option<usize>,
    /// What was found and what was done about it.
    pub message: String,
}

impl Warning {
    /// A warning tied to a line.
    pub fn at(line: usize, message: impl Into<String>) -> Warning {
        Warning {
            line: Some(line),
            message: message.into(),
        }
    }

    /// A warning about the whole file.
    pub fn general(message: impl Into<String>) -> Warning {
        Warning {
            line: None,
            message: message.into(),
        }
    }
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "line {l}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

/// The nominal frame rate of a frame time (MOTION.md §5.1): `round(1/ft)` when
/// `|ft·round(1/ft) − 1| < 1e-3`, so 0.008333 reads as 120. `None` for other frame times.
pub fn nominal_fps(frame_time: f64) -> Option<u32> {
    if !(frame_time.is_finite() && frame_time > 0.0) {
        return None;
    }
    let n = (1.0 / frame_time).round();
    if n >= 1.0 && n <= u32::MAX as f64 && (frame_time * n - 1.0).abs() < 1e-3 {
        Some(n as u32)
    } else {
        None
    }
}

/// One whitespace-separated token and where it sits.
#[derive(Clone, Copy, Debug)]
struct Token<'a> {
    text: &'a str,
    /// 1-based line number.
    line: usize,
    /// Byte offset of the end of the token within its line.
    end: usize,
}

/// A cursor over the tokens of a BVH text, line-aware so that names can take the rest of a line.
struct Lexer<'a> {
    lines: Vec<&'a str>,
    tokens: Vec<Token<'a>>,
    pos: usize,
    path: PathBuf,
}

fn is_ws(c: char) -> bool {
    c.is_ascii_whitespace() || c == '\u{0B}'
}

/// The lines of `text`: each ends at LF, CRLF or a lone CR (classic Mac OS writers). A CRLF
/// line keeps its CR, which tokenizes as whitespace.
fn split_lines(text: &str) -> Vec<&str> {
    let bytes = text.as_bytes();
    let mut lines = Vec::new();
    let mut start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        if b == b'\n' || (b == b'\r' && bytes.get(i + 1) != Some(&b'\n')) {
            // ASCII bytes are char boundaries.
            lines.push(&text[start..i]);
            start = i + 1;
        }
    }
    lines.push(&text[start..]);
    lines
}

/// What an error quotes of the file: at most [`QUOTE_CHARS`] characters, control characters
/// escaped, so that a binary file or a megabyte-long token gives a readable one-line message.
fn quote(found: String) -> String {
    const QUOTE_CHARS: usize = 60;
    let mut out: String = found
        .chars()
        .take(QUOTE_CHARS)
        .flat_map(|c| {
            let escaped: Vec<char> = if c.is_control() {
                c.escape_default().collect()
            } else {
                vec![c]
            };
            escaped
        })
        .collect();
    if found.chars().nth(QUOTE_CHARS).is_some() {
        out.push('…');
    }
    out
}

/// Deepest joint nesting accepted. Real rigs (tails, ropes, tentacles) stay in the hundreds;
/// the parser recurses once per level, and a limit keeps a pathological file from overflowing
/// the stack of a 2 MiB thread.
pub const MAX_DEPTH: usize = 1024;

impl<'a> Lexer<'a> {
    fn new(text: &'a str, path: &Path) -> Lexer<'a> {
        // A UTF-8 byte-order mark is not part of the first keyword.
        let text = text.strip_prefix('\u{FEFF}').unwrap_or(text);
        let lines = split_lines(text);
        let mut tokens = Vec::new();
        for (i, line) in lines.iter().enumerate() {
            let mut start = None;
            for (b, c) in line.char_indices() {
                if is_ws(c) {
                    if let Some(s) = start.take() {
                        tokens.push(Token {
                            text: &line[s..b],
                            line: i + 1,
                            end: b,
                        });
                    }
                } else if start.is_none() {
                    start = Some(b);
                }
            }
            if let Some(s) = start {
                tokens.push(Token {
                    text: &line[s..],
                    line: i + 1,
                    end: line.len(),
                });
            }
        }
        Lexer {
            lines,
            tokens,
            pos: 0,
            path: path.to_path_buf(),
        }
    }

    /// The line number reported at end of input: the last line that holds a token.
    fn last_line(&self) -> usize {
        self.tokens.last().map_or(1, |t| t.line)
    }

    fn peek(&self) -> Option<Token<'a>> {
        self.tokens.get(self.pos).copied()
    }

    fn next(&mut self) -> Option<Token<'a>> {
        let t = self.peek();
        if t.is_some() {
            self.pos += 1;
        }
        t
    }

    fn error(&self, line: usize, expected: impl Into<String>, found: impl Into<String>) -> Error {
        Error::Bvh {
            path: self.path.clone(),
            line,
            expected: expected.into(),
            found: quote(found.into()),
        }
    }

    fn eof_error(&self, expected: impl Into<String>) -> Error {
        self.error(self.last_line(), expected, "end of file (truncated file?)")
    }

    /// The next token, or a truncation error naming what was expected.
    fn expect_any(&mut self, expected: &str) -> Result<Token<'a>> {
        self.next().ok_or_else(|| self.eof_error(expected))
    }

    /// The next token, which must be exactly `word`.
    fn expect_word(&mut self, word: &str) -> Result<Token<'a>> {
        let t = self.expect_any(&format!("'{word}'"))?;
        if t.text == word {
            Ok(t)
        } else {
            Err(self.error(t.line, format!("'{word}'"), format!("'{}'", t.text)))
        }
    }

    /// The rest of the line after token `t`, trimmed; all its tokens are consumed. A trailing
    /// standalone `{` is left in the stream, as some writers put the brace on the name's line.
    fn rest_of_line(&mut self, t: Token<'a>) -> &'a str {
        let line = self.lines[t.line - 1];
        let mut rest = line[t.end..].trim_matches(is_ws);
        let mut brace_follows = false;
        if let Some(r) = rest.strip_suffix('{')
            && (r.is_empty() || r.ends_with(is_ws))
        {
            rest = r.trim_matches(is_ws);
            brace_follows = true;
        }
        while self.peek().is_some_and(|n| n.line == t.line) {
            self.pos += 1;
        }
        if brace_follows {
            // The last token of the line is that `{`.
            self.pos -= 1;
        }
        rest
    }

    fn number(&mut self, what: &str) -> Result<f64> {
        let t = self.expect_any(what)?;
        parse_number(t.text)
            .ok_or_else(|| self.error(t.line, what.to_string(), format!("'{}'", t.text)))
    }

    fn count(&mut self, what: &str) -> Result<(usize, usize)> {
        let t = self.expect_any(what)?;
        t.text
            .parse::<usize>()
            .map(|n| (n, t.line))
            .map_err(|_| self.error(t.line, what.to_string(), format!("'{}'", t.text)))
    }
}

/// Parses a finite f64 (exponents of any width included); `None` for NaN, infinities and
/// anything that is not a number.
fn parse_number(s: &str) -> Option<f64> {
    // Rust accepts "inf"/"nan" spellings; BVH values must be finite.
    s.parse::<f64>().ok().filter(|v| v.is_finite())
}

/// Parses a BVH text. `path` is used in messages only.
pub fn parse_str(text: &str, path: &Path, opts: &ReadOptions) -> Result<(Motion, Vec<Warning>)> {
    let mut lx = Lexer::new(text, path);
    let mut warnings = Vec::new();

    lx.expect_word("HIERARCHY")?;
    let root_kw = lx.expect_any("'ROOT'")?;
    if root_kw.text != "ROOT" {
        return Err(lx.error(root_kw.line, "'ROOT'", format!("'{}'", root_kw.text)));
    }
    let mut joints: Vec<Joint> = Vec::new();
    parse_joint(&mut lx, root_kw, None, 0, &mut joints)?;

    let t = lx.expect_any("'MOTION'")?;
    match t.text {
        "MOTION" => {}
        "ROOT" => {
            return Err(lx.error(
                t.line,
                "'MOTION' (only one ROOT is supported)",
                "a second 'ROOT'",
            ));
        }
        other => return Err(lx.error(t.line, "'MOTION'", format!("'{other}'"))),
    }

    // `Frames: N`, tolerating `Frames : N`.
    let t = lx.expect_any("'Frames:'")?;
    match t.text {
        "Frames:" => {}
        "Frames" => {
            lx.expect_word(":")?;
        }
        other => return Err(lx.error(t.line, "'Frames:'", format!("'{other}'"))),
    }
    let (declared, frames_line) = lx.count("a frame count")?;

    // `Frame Time: ft`, tolerating `Frame Time : ft`.
    lx.expect_word("Frame")?;
    let t = lx.expect_any("'Time:'")?;
    match t.text {
        "Time:" => {}
        "Time" => {
            lx.expect_word(":")?;
        }
        other => return Err(lx.error(t.line, "'Time:'", format!("'{other}'"))),
    }
    let ft_tok = lx.expect_any("a frame time")?;
    let frame_time = parse_number(ft_tok.text).ok_or_else(|| {
        lx.error(
            ft_tok.line,
            "a finite frame time",
            format!("'{}'", ft_tok.text),
        )
    })?;
    if frame_time <= 0.0 {
        return Err(lx.error(
            ft_tok.line,
            "a frame time > 0",
            format!("'{}'", ft_tok.text),
        ));
    }
    if frame_time == 1.0 {
        warnings.push(Warning::at(
            ft_tok.line,
            "Frame Time is 1 s (1 fps): probable writer bug (GANimator-style writers hard-code it)",
        ));
    }

    let skeleton = Skeleton::new(joints).map_err(|source| Error::Skeleton {
        path: path.to_path_buf(),
        source,
    })?;
    let n = skeleton.channel_count();

    // Rows: one per non-empty line; every row holds exactly n values.
    let mut values = Vec::with_capacity(declared.saturating_mul(n).min(1 << 24));
    let mut rows = 0usize;
    if n == 0 {
        if let Some(t) = lx.peek() {
            return Err(lx.error(
                t.line,
                "no values (the skeleton has no channels)",
                format!("'{}'", t.text),
            ));
        }
        rows = declared;
    } else {
        while let Some(first) = lx.peek() {
            let line = first.line;
            let mut k = 0usize;
            while let Some(t) = lx.peek() {
                if t.line != line {
                    break;
                }
                lx.pos += 1;
                let v = parse_number(t.text)
                    .ok_or_else(|| lx.error(line, "a finite number", format!("'{}'", t.text)))?;
                k += 1;
                if k <= n {
                    values.push(v);
                }
            }
            if k != n {
                return Err(lx.error(
                    line,
                    format!("{n} values on frame row {}", rows + 1),
                    format!("{k} values"),
                ));
            }
            rows += 1;
        }
    }
    if rows != declared {
        let msg = format!("'Frames: {declared}' but the file holds {rows} frame rows");
        if opts.strict {
            return Err(lx.error(
                frames_line,
                format!("{declared} frame rows"),
                format!("{rows} rows"),
            ));
        }
        warnings.push(Warning::at(
            frames_line,
            format!("{msg}; using the {rows} rows present"),
        ));
    }

    check_scale_channels(&skeleton, &values, rows, &mut warnings);

    let frames = Frames::new(n, if n == 0 { 0 } else { rows }, values)
        .ok_or_else(|| lx.error(lx.last_line(), "whole frame rows", "a partial row"))?;
    Ok((
        Motion {
            skeleton,
            frames,
            frame_count: rows,
            frame_time,
        },
        warnings,
    ))
}

/// Warns once per scale channel whose value is not 1 on some frame (scale is ignored).
fn check_scale_channels(
    skeleton: &Skeleton,
    values: &[f64],
    rows: usize,
    warnings: &mut Vec<Warning>,
) {
    let n = skeleton.channel_count();
    for (j, joint) in skeleton.joints().iter().enumerate() {
        for (k, c) in joint.channels.iter().enumerate() {
            if !matches!(c, Channel::Xscale | Channel::Yscale | Channel::Zscale) {
                continue;
            }
            let col = skeleton.channel_start(j) + k;
            let bad = (0..rows).filter(|&f| values[f * n + col] != 1.0).count();
            if bad > 0 {
                warnings.push(Warning::general(format!(
                    "joint '{}': {} is not 1 on {bad} frame(s); scale channels are ignored",
                    joint.name,
                    c.bvh_name()
                )));
            }
        }
    }
}

/// Parses `ROOT|JOINT name { OFFSET … CHANNELS … children }`; `kw` is the keyword already read.
/// `depth` is the number of ancestors (0 for the root).
fn parse_joint<'a>(
    lx: &mut Lexer<'a>,
    kw: Token<'a>,
    parent: Option<usize>,
    depth: usize,
    joints: &mut Vec<Joint>,
) -> Result<()> {
    if depth >= MAX_DEPTH {
        return Err(lx.error(
            kw.line,
            format!("joints nested at most {MAX_DEPTH} deep"),
            format!("a joint at depth {}", depth + 1),
        ));
    }
    let name = lx.rest_of_line(kw);
    if name.is_empty() {
        return Err(lx.error(
            kw.line,
            format!("a joint name after '{}'", kw.text),
            "end of line",
        ));
    }
    lx.expect_word("{")?;
    // How messages name the joint: clipped and escaped like any quoted file text.
    let label = quote(name.to_string());
    let index = joints.len();
    joints.push(Joint {
        name: name.to_string(),
        parent,
        offset: DVec3::ZERO,
        channels: Vec::new(),
        end_sites: Vec::new(),
    });
    let mut have_offset = false;
    let mut have_channels = false;
    loop {
        let t = lx.expect_any(&format!("'}}' closing joint '{label}'"))?;
        match t.text {
            "OFFSET" => {
                if have_offset {
                    return Err(lx.error(t.line, "one OFFSET per joint", "a second 'OFFSET'"));
                }
                joints[index].offset = read_offset(lx)?;
                have_offset = true;
            }
            "CHANNELS" => {
                if have_channels {
                    return Err(lx.error(t.line, "one CHANNELS per joint", "a second 'CHANNELS'"));
                }
                let (n, _) = lx.count("a channel count")?;
                let mut channels = Vec::with_capacity(n.min(64));
                for _ in 0..n {
                    let c = lx.expect_any("a channel name")?;
                    let ch = Channel::from_bvh_name(c.text).ok_or_else(|| {
                        lx.error(
                            c.line,
                            "a channel name (X/Y/Z followed by position, rotation or scale)",
                            format!("'{}'", c.text),
                        )
                    })?;
                    if channels.contains(&ch) {
                        return Err(lx.error(
                            c.line,
                            "distinct channels",
                            format!("a second '{}'", c.text),
                        ));
                    }
                    channels.push(ch);
                }
                joints[index].channels = channels;
                have_channels = true;
            }
            "JOINT" => {
                if !have_offset {
                    return Err(lx.error(t.line, format!("OFFSET of joint '{label}'"), "'JOINT'"));
                }
                parse_joint(lx, t, Some(index), depth + 1, joints)?;
            }
            "End" if lx.peek().is_some_and(|n| n.text == "Site") => {
                if !have_offset {
                    return Err(lx.error(
                        t.line,
                        format!("OFFSET of joint '{label}'"),
                        "'End Site'",
                    ));
                }
                lx.next();
                lx.expect_word("{")?;
                let o = lx.expect_any("'OFFSET'")?;
                if o.text != "OFFSET" {
                    return Err(lx.error(o.line, "'OFFSET' in End Site", format!("'{}'", o.text)));
                }
                let off = read_offset(lx)?;
                joints[index].end_sites.push(off);
                lx.expect_word("}")?;
            }
            "}" => {
                if !have_offset {
                    return Err(lx.error(t.line, format!("OFFSET of joint '{label}'"), "'}'"));
                }
                return Ok(());
            }
            other => {
                return Err(lx.error(
                    t.line,
                    format!("OFFSET, CHANNELS, JOINT, End Site or '}}' in joint '{label}'"),
                    format!("'{other}'"),
                ));
            }
        }
    }
}

fn read_offset(lx: &mut Lexer<'_>) -> Result<DVec3> {
    let x = lx.number("an OFFSET x value")?;
    let y = lx.number("an OFFSET y value")?;
    let z = lx.number("an OFFSET z value")?;
    Ok(DVec3::new(x, y, z))
}

/// Reads and parses a BVH file.
pub fn read_file(path: &Path, opts: &ReadOptions) -> Result<(Motion, Vec<Warning>)> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_str(&decode(bytes), path, opts)
}

/// The file's text: UTF-8 when it is valid UTF-8, else Latin-1 (ISO 8859-1), byte for byte.
/// Latin-1 names occur in the wild (`Sp\xe9ine`); reading them as Latin-1 keeps every name
/// distinct and exact, where replacing bad bytes with U+FFFD would merge `\xe9` and `\xe8`.
fn decode(bytes: Vec<u8>) -> String {
    String::from_utf8(bytes)
        .unwrap_or_else(|e| e.into_bytes().into_iter().map(char::from).collect())
}

/// A channel value with 6 fixed decimals; negative zero prints as `0.000000`.
fn fmt_value(out: &mut String, v: f64) {
    let start = out.len();
    let _ = write!(out, "{v:.6}");
    if &out[start..] == "-0.000000" {
        out.truncate(start);
        out.push_str("0.000000");
    }
}

/// An offset component: 6 decimals when that is exact, else the shortest exact form, so that
/// offsets survive a round trip unchanged.
fn fmt_offset(out: &mut String, v: f64) {
    let fixed = format!("{v:.6}");
    if fixed.parse::<f64>().ok() == Some(v) {
        out.push_str(if fixed == "-0.000000" {
            "0.000000"
        } else {
            &fixed
        });
    } else {
        let _ = write!(out, "{v}");
    }
}

/// The frame time with at least 8 significant digits that parses back to exactly `ft`.
fn fmt_frame_time(ft: f64) -> String {
    if ft > 0.0 && ft.is_finite() {
        let mag = ft.log10().floor() as i32;
        let decimals = (7 - mag).clamp(0, 30) as usize;
        let s = format!("{ft:.decimals$}");
        if s.parse::<f64>().ok() == Some(ft) {
            return s;
        }
    }
    format!("{ft}")
}

fn write_joint(out: &mut String, skel: &Skeleton, j: usize, depth: usize) {
    let joint = skel.joint(j);
    let ind = "\t".repeat(depth);
    let kw = if joint.parent.is_none() {
        "ROOT"
    } else {
        "JOINT"
    };
    let _ = writeln!(out, "{ind}{kw} {}", joint.name);
    let _ = writeln!(out, "{ind}{{");
    let write_off = |out: &mut String, ind: &str, o: DVec3| {
        out.push_str(ind);
        out.push_str("\tOFFSET");
        for v in [o.x, o.y, o.z] {
            out.push(' ');
            fmt_offset(out, v);
        }
        out.push('\n');
    };
    write_off(out, &ind, joint.offset);
    let _ = write!(out, "{ind}\tCHANNELS {}", joint.channels.len());
    for c in &joint.channels {
        out.push(' ');
        out.push_str(c.bvh_name());
    }
    out.push('\n');
    for c in skel.children(j) {
        write_joint(out, skel, c, depth + 1);
    }
    for e in &joint.end_sites {
        let _ = writeln!(out, "{ind}\tEnd Site");
        let _ = writeln!(out, "{ind}\t{{");
        write_off(out, &format!("{ind}\t"), *e);
        let _ = writeln!(out, "{ind}\t}}");
    }
    let _ = writeln!(out, "{ind}}}");
}

/// Writes a motion as BVH text: LF, TAB indentation, values with 6 fixed decimals, the frame time
/// with ≥ 8 significant digits. Children are written in file order, then End Sites.
pub fn write_string(motion: &Motion) -> String {
    let skel = &motion.skeleton;
    let n = skel.channel_count();
    let mut out = String::with_capacity(4096 + motion.frame_count * n * 11);
    out.push_str("HIERARCHY\n");
    write_joint(&mut out, skel, 0, 0);
    out.push_str("MOTION\n");
    let _ = writeln!(out, "Frames: {}", motion.frame_count);
    let _ = writeln!(out, "Frame Time: {}", fmt_frame_time(motion.frame_time));
    if n > 0 {
        for f in 0..motion.frames.len() {
            for (k, &v) in motion.frames.row(f).iter().enumerate() {
                if k > 0 {
                    out.push(' ');
                }
                fmt_value(&mut out, v);
            }
            out.push('\n');
        }
    }
    out
}

/// Writes a motion to a BVH file atomically: the text goes to `<path>.tmp`, which is then renamed.
pub fn write_file(motion: &Motion, path: &Path) -> Result<()> {
    crate::atomic::write_atomic(path, write_string(motion).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::Channel::*;

    const P: &str = "test.bvh";

    fn parse(text: &str) -> Result<(Motion, Vec<Warning>)> {
        parse_str(text, Path::new(P), &ReadOptions::default())
    }

    fn parse_strict(text: &str) -> Result<(Motion, Vec<Warning>)> {
        parse_str(text, Path::new(P), &ReadOptions { strict: true })
    }

    /// The error's line and its expected/found texts; panics (test failure) for other variants.
    fn bvh_err(r: Result<(Motion, Vec<Warning>)>) -> (usize, String, String) {
        match r {
            Err(Error::Bvh {
                line,
                expected,
                found,
                path,
            }) => {
                assert_eq!(path, Path::new(P));
                (line, expected, found)
            }
            Err(e) => panic!("expected Error::Bvh, got {e}"),
            Ok(_) => panic!("expected an error, got Ok"),
        }
    }

    /// A two-joint file with one End Site; `rows` is appended after the header.
    fn simple(frames: &str, ft: &str, rows: &str) -> String {
        format!(
            "HIERARCHY\nROOT Hips\n{{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\tJOINT Spine\n\t{{\n\t\tOFFSET 0 10 0\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\tEnd Site\n\t\t{{\n\t\t\tOFFSET 0 5 0\n\t\t}}\n\t}}\n}}\nMOTION\nFrames: {frames}\nFrame Time: {ft}\n{rows}"
        )
    }

    const ROWS2: &str = "1 2 3 10 20 30 4 5 6\n1.5 2.5 3.5 11 21 31 7 8 9\n";

    #[test]
    fn parses_a_plain_file() {
        let (m, w) = parse(&simple("2", "0.0333333", ROWS2)).unwrap();
        assert!(w.is_empty(), "{w:?}");
        assert_eq!(m.frame_count, 2);
        assert_eq!(m.skeleton.len(), 2);
        assert_eq!(m.skeleton.joint(1).name, "Spine");
        assert_eq!(m.skeleton.joint(1).parent, Some(0));
        assert_eq!(m.skeleton.joint(1).offset, DVec3::new(0.0, 10.0, 0.0));
        assert_eq!(
            m.skeleton.joint(1).end_sites,
            vec![DVec3::new(0.0, 5.0, 0.0)]
        );
        assert_eq!(
            m.frames.row(1),
            &[1.5, 2.5, 3.5, 11.0, 21.0, 31.0, 7.0, 8.0, 9.0]
        );
        assert_eq!(m.frame_time, 0.0333333);
    }

    #[test]
    fn pitfall_1_crlf_tabs_indented_rows_trailing_blanks() {
        let text = simple(
            "\t2 ",
            "\t0.0333333  ",
            " \t1 2 3 10 20 30 4 5 6  \n\t1.5 2.5 3.5 11 21 31 7 8 9\t\n\n",
        )
        .replace('\n', "\r\n")
        .replace("\tOFFSET", "  \t OFFSET");
        let (m, w) = parse(&text).unwrap();
        assert!(w.is_empty(), "{w:?}");
        assert_eq!(m.frame_count, 2);
        assert_eq!(m.frames.row(1)[8], 9.0);
        // No '\r' leaks into names.
        assert_eq!(m.skeleton.joint(0).name, "Hips");
    }

    #[test]
    fn lone_cr_line_endings_read_like_lf() {
        let lf = simple(
            "2",
            "0.0333333",
            "1 2 3 10 20 30 4 5 6\n1.5 2.5 3.5 11 21 31 7 8 9\n",
        );
        let (want, _) = parse(&lf).unwrap();
        let (got, w) = parse(&lf.replace('\n', "\r")).unwrap();
        assert!(w.is_empty(), "{w:?}");
        assert_eq!(got.skeleton.joint(0).name, "Hips");
        assert_eq!(got.frames.row(1), want.frames.row(1));
        // Line numbers count CR-ended lines as lines.
        let bad = lf
            .replace("OFFSET 0 0 0", "OFFSET 0 0 x")
            .replace('\n', "\r");
        let (line, _, found) = bvh_err(parse(&bad));
        assert_eq!(
            line,
            bvh_err(parse(&lf.replace("OFFSET 0 0 0", "OFFSET 0 0 x"))).0
        );
        assert_eq!(found, "'x'");
    }

    #[test]
    fn latin1_names_are_read_exactly_and_stay_distinct() {
        let text = simple("1", "0.0333333", "1 2 3 10 20 30 4 5 6\n");
        let latin1 = |name: &[u8]| -> Vec<u8> {
            let mut bytes = text.replace("Spine", "@").into_bytes();
            let at = bytes.iter().position(|&b| b == b'@').unwrap();
            bytes.splice(at..=at, name.iter().copied());
            bytes
        };
        let a = parse_str(
            &decode(latin1(b"Sp\xe9ine")),
            Path::new(P),
            &ReadOptions::default(),
        );
        let b = parse_str(
            &decode(latin1(b"Sp\xe8ine")),
            Path::new(P),
            &ReadOptions::default(),
        );
        assert_eq!(a.unwrap().0.skeleton.joint(1).name, "Spéine");
        assert_eq!(b.unwrap().0.skeleton.joint(1).name, "Spèine");
        // Valid UTF-8 is read as UTF-8.
        assert_eq!(decode("Spéine".as_bytes().to_vec()), "Spéine");
    }

    #[test]
    fn errors_quote_at_most_60_characters_and_escape_control_bytes() {
        let long = "A".repeat(100_000);
        let (_, _, found) = bvh_err(parse(&format!("{long}\n")));
        assert_eq!(found, format!("'{}…", "A".repeat(59)));
        // A joint name quoted in what was expected is clipped too.
        let named = format!("HIERARCHY\nROOT {long}\n{{\nFOO\n");
        let (_, expected, _) = bvh_err(parse(&named));
        assert!(expected.len() < 200 && expected.contains('…'), "{expected}");
        let (_, _, found) = bvh_err(parse("\u{1}\u{7f}garbage"));
        assert_eq!(found, "'\\u{1}\\u{7f}garbage'");
    }

    #[test]
    fn nesting_deeper_than_the_limit_is_an_error_not_a_stack_overflow() {
        let chain = |depth: usize| {
            let mut t = String::from("HIERARCHY\nROOT J0\n{\nOFFSET 0 0 0\nCHANNELS 0\n");
            for d in 1..depth {
                t += &format!("JOINT J{d}\n{{\nOFFSET 0 1 0\nCHANNELS 0\n");
            }
            t += &"}\n".repeat(depth);
            t + "MOTION\nFrames: 1\nFrame Time: 0.0333333\n\n"
        };
        let (m, _) = parse(&chain(MAX_DEPTH)).unwrap();
        assert_eq!(m.skeleton.len(), MAX_DEPTH);
        let (line, expected, found) = bvh_err(parse(&chain(MAX_DEPTH + 1)));
        // The deepest joint's `JOINT` line: 5 header lines, then 4 lines per joint.
        assert_eq!(line, 6 + 4 * (MAX_DEPTH - 1));
        assert!(expected.contains("1024"), "{expected}");
        assert_eq!(found, "a joint at depth 1025");
        // Far past the limit, the parser stops at the limit: no overflow on a 2 MiB stack.
        assert!(matches!(parse(&chain(50_000)), Err(Error::Bvh { .. })));
    }

    #[test]
    fn pitfall_2_exponents_negative_zero_long_frame_time() {
        let rows = "-5.93124e-014 1.2e-05 -0.000000 1E+2 +3 .5 4. -1e-300 6\n";
        let (m, _) = parse(&simple("1", "0.033333333333333333", rows)).unwrap();
        let r = m.frames.row(0);
        assert_eq!(r[0], -5.93124e-14);
        assert_eq!(r[1], 1.2e-5);
        assert_eq!(r[2], 0.0);
        assert_eq!(r[3], 100.0);
        assert_eq!(r[4], 3.0);
        assert_eq!(r[5], 0.5);
        assert_eq!(r[6], 4.0);
        assert_eq!(r[7], -1e-300);
        assert_eq!(m.frame_time, 1.0 / 30.0);
    }

    #[test]
    fn pitfall_2_rejects_nan_and_infinity() {
        let text = simple(
            "2",
            "0.0333333",
            "1 2 3 10 20 30 4 5 6\n1 2 3 NaN 20 30 4 5 6\n",
        );
        let (line, expected, found) = bvh_err(parse(&text));
        assert_eq!(line, 20);
        assert!(expected.contains("finite"), "{expected}");
        assert_eq!(found, "'NaN'");
        let text = simple("1", "0.0333333", ROWS2).replace("OFFSET 0 10 0", "OFFSET 0 inf 0");
        let (line, expected, _) = bvh_err(parse(&text));
        assert_eq!(line, 8);
        assert!(expected.contains("OFFSET y"), "{expected}");
        let (line, _, _) = bvh_err(parse(&simple("2", "nan", ROWS2)));
        assert_eq!(line, 18);
    }

    #[test]
    fn pitfall_3_names_are_the_rest_of_the_line() {
        let text = "HIERARCHY\nROOT mixamorig:Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 3 Xposition Yposition Zposition\n\tJOINT toe1-1.R \n\t{\n\t\tOFFSET 1 0 0\n\t\tCHANNELS 1 Xrotation\n\t\tJOINT End\n\t\t{\n\t\t\tOFFSET 0 1 0\n\t\t\tCHANNELS 0\n\t\t\tEnd Site\n\t\t\t{\n\t\t\t\tOFFSET 0 2 0\n\t\t\t}\n\t\t}\n\t}\n\tJOINT __Jaw bone {\n\t\tOFFSET 0 0 1\n\t}\n}\nMOTION\nFrames: 1\nFrame Time: 0.04\n0 0 0 45\n";
        let (m, _) = parse(text).unwrap();
        let names: Vec<&str> = m
            .skeleton
            .joints()
            .iter()
            .map(|j| j.name.as_str())
            .collect();
        assert_eq!(
            names,
            vec!["mixamorig:Hips", "toe1-1.R", "End", "__Jaw bone"]
        );
        assert_eq!(
            m.skeleton.joint(2).end_sites,
            vec![DVec3::new(0.0, 2.0, 0.0)]
        );
        assert_eq!(m.skeleton.joint(3).parent, Some(0));
        assert!(m.skeleton.joint(3).channels.is_empty());
        // Names survive the writer verbatim.
        let (m2, _) = parse(&write_string(&m)).unwrap();
        assert_eq!(m2, m);
    }

    #[test]
    fn pitfall_4_end_sites_and_leaves_without_them() {
        let text = "HIERARCHY\nROOT a\n{\n\tOFFSET 0 0 0\n\tCHANNELS 3 Zrotation Yrotation Xrotation\n\tJOINT b\n\t{\n\t\tOFFSET 1 0 0\n\t\tCHANNELS 3 Zrotation Yrotation Xrotation\n\t}\n\tEnd Site\n\t{\n\t\tOFFSET 0.5 0.25 -0.125\n\t}\n}\nMOTION\nFrames: 1\nFrame Time: 0.5\n1 2 3 4 5 6\n";
        let (m, _) = parse(text).unwrap();
        assert!(m.skeleton.joint(1).end_sites.is_empty());
        assert_eq!(
            m.skeleton.joint(0).end_sites,
            vec![DVec3::new(0.5, 0.25, -0.125)]
        );
        let (m2, _) = parse(&write_string(&m)).unwrap();
        assert_eq!(m2.skeleton, m.skeleton);
    }

    #[test]
    fn pitfall_5_channel_counts_0_3_6_9_any_order_and_scale() {
        let text = "HIERARCHY\nROOT r\n{\n\tOFFSET 0 0 0\n\tCHANNELS 9 Xscale Yrotation Xposition Yscale Zposition Zscale Xrotation Yposition Zrotation\n\tJOINT a\n\t{\n\t\tOFFSET 1 0 0\n\t\tCHANNELS 0\n\t\tJOINT b\n\t\t{\n\t\t\tOFFSET 1 0 0\n\t\t\tCHANNELS 6 Zrotation Xposition Yrotation Yposition Zposition Xrotation\n\t\t\tJOINT c\n\t\t\t{\n\t\t\t\tOFFSET 1 0 0\n\t\t\t\tCHANNELS 2 Yrotation Xrotation\n\t\t\t}\n\t\t}\n\t}\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n1 2 3 1 4 1 5 6 7  8 9 10 11 12 13  14 15\n2 2 3 1 4 1 5 6 7  8 9 10 11 12 13  14 15\n";
        let (m, w) = parse(text).unwrap();
        let s = &m.skeleton;
        assert_eq!(s.channel_count(), 17);
        assert_eq!(s.joint(0).channels[..3], [Xscale, Yrotation, Xposition]);
        assert!(s.joint(1).channels.is_empty());
        assert_eq!(
            s.joint(2).channels,
            vec![
                Zrotation, Xposition, Yrotation, Yposition, Zposition, Xrotation
            ]
        );
        assert_eq!(
            s.joint(3).rotation_axes(),
            vec![crate::Axis::Y, crate::Axis::X]
        );
        assert_eq!(s.channel_start(3), 15);
        // Xscale is 2 on one frame: one warning naming the joint and channel.
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].message.contains("'r'")
                && w[0].message.contains("Xscale")
                && w[0].message.contains("1 frame")
        );
        assert_eq!(parse(&write_string(&m)).unwrap().0, m);
    }

    #[test]
    fn pitfall_5_rotation_only_and_zero_channel_roots() {
        let rot_root = simple("1", "0.1", "10 20 30 4 5 6\n").replace(
            "CHANNELS 6 Xposition Yposition Zposition Zrotation",
            "CHANNELS 3 Zrotation",
        );
        let (m, _) = parse(&rot_root).unwrap();
        assert!(!m.skeleton.joint(0).has_position());
        assert_eq!(m.frames.row(0)[0], 10.0);
        let zero_root = simple("1", "0.1", "4 5 6\n").replace(
            "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
            "CHANNELS 0",
        );
        let (m, _) = parse(&zero_root).unwrap();
        assert_eq!(m.skeleton.channel_count(), 3);
        assert_eq!(m.frames.row(0), &[4.0, 5.0, 6.0]);
        // A skeleton with no channels at all: the frame count comes from `Frames:`.
        let none = zero_root.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 0");
        let none = none.replace("4 5 6\n", "\n");
        let (m, w) = parse(&none.replace("Frames: 1", "Frames: 3")).unwrap();
        assert!(w.is_empty(), "{w:?}");
        assert_eq!(m.frame_count, 3);
        let (m2, _) = parse(&write_string(&m)).unwrap();
        assert_eq!(m2.frame_count, 3);
    }

    #[test]
    fn pitfall_6_per_joint_orders_are_kept() {
        let text = simple("2", "0.1", ROWS2).replace(
            "CHANNELS 3 Zrotation Xrotation Yrotation",
            "CHANNELS 3 Xrotation Zrotation Yrotation",
        );
        let (m, _) = parse(&text).unwrap();
        use crate::Axis::*;
        assert_eq!(m.skeleton.joint(0).rotation_axes(), vec![Z, X, Y]);
        assert_eq!(m.skeleton.joint(1).rotation_axes(), vec![X, Z, Y]);
    }

    #[test]
    fn pitfall_7_frames_mismatch_warns_or_fails_in_strict_mode() {
        for declared in ["1", "5"] {
            let text = simple(declared, "0.1", ROWS2);
            let (m, w) = parse(&text).unwrap();
            assert_eq!(m.frame_count, 2, "the rows present are used");
            assert_eq!(w.len(), 1);
            assert_eq!(w[0].line, Some(17));
            assert!(
                w[0].message.contains(&format!("Frames: {declared}")),
                "{}",
                w[0]
            );
            let (line, expected, found) = bvh_err(parse_strict(&text));
            assert_eq!(line, 17);
            assert!(
                expected.contains(declared) && found.contains('2'),
                "{expected} / {found}"
            );
        }
        assert!(parse_strict(&simple("2", "0.1", ROWS2)).is_ok());
    }

    #[test]
    fn pitfall_7_bad_row_length_names_the_line() {
        let text = simple(
            "3",
            "0.1",
            "1 2 3 10 20 30 4 5 6\n1 2 3 10 20 30 4 5\n1 2 3 10 20 30 4 5 6\n",
        );
        let (line, expected, found) = bvh_err(parse(&text));
        assert_eq!(line, 20);
        assert!(
            expected.contains("9 values") && expected.contains("row 2"),
            "{expected}"
        );
        assert_eq!(found, "8 values");
        let text = simple("1", "0.1", "1 2 3 10 20 30 4 5 6 7\n");
        let (line, _, found) = bvh_err(parse(&text));
        assert_eq!((line, found.as_str()), (19, "10 values"));
    }

    #[test]
    fn pitfall_8_frame_times() {
        let (line, expected, _) = bvh_err(parse(&simple("2", "0", ROWS2)));
        assert_eq!(line, 18);
        assert!(expected.contains("> 0"));
        let (line, _, found) = bvh_err(parse(&simple("2", "-0.1", ROWS2)));
        assert_eq!((line, found.as_str()), (18, "'-0.1'"));
        let (m, w) = parse(&simple("2", "1.0", ROWS2)).unwrap();
        assert_eq!(m.frame_time, 1.0);
        assert_eq!(w.len(), 1);
        assert!(w[0].message.contains("probable writer bug"));
        assert_eq!(w[0].line, Some(18));
        assert_eq!(nominal_fps(0.008333), Some(120));
        assert_eq!(nominal_fps(0.0083333), Some(120));
        assert_eq!(nominal_fps(1.0 / 30.0), Some(30));
        assert_eq!(nominal_fps(0.041667), Some(24));
        assert_eq!(nominal_fps(0.0123), None);
        assert_eq!(nominal_fps(0.0), None);
        assert_eq!(nominal_fps(f64::NAN), None);
    }

    #[test]
    fn pitfall_15_two_roots_is_an_error() {
        let text = simple("2", "0.1", ROWS2)
            .replace("MOTION\n", "ROOT Other\n{\n\tOFFSET 0 0 0\n}\nMOTION\n");
        let (line, expected, found) = bvh_err(parse(&text));
        assert_eq!(line, 16);
        assert!(expected.contains("only one ROOT"), "{expected}");
        assert!(found.contains("ROOT"));
    }

    #[test]
    fn truncated_files_are_errors() {
        let full = simple("2", "0.1", ROWS2);
        // Cut inside the hierarchy (after `JOINT Spine`'s OFFSET line).
        let cut = &full[..full.find("\t\tCHANNELS 3").unwrap()];
        let (line, _, found) = bvh_err(parse(cut));
        assert_eq!(line, 8);
        assert!(found.contains("end of file"));
        // Cut in the middle of the last row.
        let cut = &full[..full.len() - 4];
        let (line, _, found) = bvh_err(parse(cut));
        assert_eq!((line, found.as_str()), (20, "7 values"));
        // Cut before MOTION.
        let cut = &full[..full.find("MOTION").unwrap()];
        let (line, expected, _) = bvh_err(parse(cut));
        assert_eq!(line, 15);
        assert!(expected.contains("MOTION"));
        // Cut right after `Frame Time:`.
        let cut = &full[..full.find("0.1").unwrap()];
        let (_, expected, _) = bvh_err(parse(cut));
        assert!(expected.contains("frame time"));
        // Empty input.
        let (line, expected, _) = bvh_err(parse(""));
        assert_eq!(line, 1);
        assert!(expected.contains("HIERARCHY"));
    }

    #[test]
    fn no_prefix_of_a_file_panics() {
        let full = simple("2", "0.1", ROWS2);
        for end in 0..full.len() {
            // Every prefix either parses (row boundaries) or gives an error; none panics.
            let _ = parse(&full[..end]);
        }
    }

    #[test]
    fn unknown_channel_is_an_error() {
        let text = simple("2", "0.1", ROWS2).replace(
            "Zrotation Xrotation Yrotation\n\t\tEnd",
            "Zrotation Xrotation Wrotation\n\t\tEnd",
        );
        let (line, expected, found) = bvh_err(parse(&text));
        assert_eq!(line, 9);
        assert!(expected.contains("channel name"));
        assert_eq!(found, "'Wrotation'");
        // A count larger than the names present runs into the next keyword.
        let text = simple("2", "0.1", ROWS2).replace(
            "CHANNELS 3 Zrotation Xrotation Yrotation",
            "CHANNELS 4 Zrotation Xrotation Yrotation",
        );
        let (line, _, found) = bvh_err(parse(&text));
        assert_eq!((line, found.as_str()), (10, "'End'"));
    }

    #[test]
    fn brace_errors() {
        // Missing closing brace of Spine: MOTION is found where '}' was expected.
        let full = simple("2", "0.1", ROWS2);
        let text = full.replacen("\t}\n}\nMOTION", "}\nMOTION", 1);
        let (line, expected, found) = bvh_err(parse(&text));
        assert_eq!(line, 15);
        assert!(
            expected.contains("'}' closing joint 'Hips'") || expected.contains("in joint 'Hips'"),
            "{expected}"
        );
        assert_eq!(found, "'MOTION'");
        // One brace too many.
        let text = full.replacen("}\nMOTION", "}\n}\nMOTION", 1);
        let (line, expected, found) = bvh_err(parse(&text));
        assert_eq!((line, found.as_str()), (16, "'}'"));
        assert!(expected.contains("MOTION"));
        // Missing opening brace.
        let text = full.replacen("JOINT Spine\n\t{", "JOINT Spine\n", 1);
        let (line, expected, found) = bvh_err(parse(&text));
        assert_eq!(
            (line, expected.as_str(), found.as_str()),
            (8, "'{'", "'OFFSET'")
        );
    }

    #[test]
    fn missing_motion_and_headers() {
        let full = simple("2", "0.1", ROWS2);
        let (line, expected, found) = bvh_err(parse(&full.replace("MOTION", "MOTIONS")));
        assert_eq!((line, found.as_str()), (16, "'MOTIONS'"));
        assert!(expected.contains("MOTION"));
        let (line, _, found) = bvh_err(parse(&full.replace("Frames: 2", "Frames: two")));
        assert_eq!((line, found.as_str()), (17, "'two'"));
        let (line, _, _) = bvh_err(parse(&full.replace("Frame Time:", "FrameTime:")));
        assert_eq!(line, 18);
        // `Frames : 2` and `Frame Time : 0.1` are tolerated.
        let spaced = full
            .replace("Frames:", "Frames :")
            .replace("Time:", "Time :");
        assert_eq!(parse(&spaced).unwrap().0.frame_count, 2);
    }

    #[test]
    fn writer_format_and_exact_round_trip() {
        let text = simple(
            "2",
            "0.0083333",
            "1 2 3 10 20 30 4 5 6\n-0.0000001 2.123456789 3 436 -200.5 30 4 5 6\n",
        )
        .replace("OFFSET 0 10 0", "OFFSET 0.1234567891 10 -0");
        let (m, _) = parse(&text).unwrap();
        let out = write_string(&m);
        assert!(!out.contains('\r'));
        assert!(
            out.contains("\n\tJOINT Spine\n\t{\n\t\tOFFSET 0.1234567891 10.000000 0.000000\n"),
            "{out}"
        );
        assert!(
            out.contains("\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0.000000 5.000000 0.000000\n\t\t}\n"),
            "{out}"
        );
        assert!(out.contains("Frame Time: 0.0083333000\n"), "{out}");
        assert!(out.ends_with("0.000000 2.123457 3.000000 436.000000 -200.500000 30.000000 4.000000 5.000000 6.000000\n"), "{out}");
        let (m2, w) = parse_strict(&out).unwrap();
        assert!(w.is_empty());
        assert_eq!(m2.skeleton, m.skeleton);
        assert_eq!(m2.frame_time, m.frame_time);
        let err = m
            .frames
            .values()
            .iter()
            .zip(m2.frames.values())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err <= 5e-7, "{err}");
        // Frame times that need more digits keep all of them.
        assert_eq!(
            fmt_frame_time(1.0 / 30.0).parse::<f64>().unwrap(),
            1.0 / 30.0
        );
        assert_eq!(fmt_frame_time(0.5), "0.50000000");
        assert_eq!(fmt_frame_time(0.041667), "0.041667000");
    }

    #[test]
    fn write_file_is_atomic_and_readable() {
        let dir = std::env::temp_dir().join(format!("sinmdm-bvh-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("out.bvh");
        let (m, _) = parse(&simple("2", "0.1", ROWS2)).unwrap();
        write_file(&m, &path).unwrap();
        assert!(!dir.join("out.bvh.tmp").exists());
        let (m2, _) = read_file(&path, &ReadOptions { strict: true }).unwrap();
        assert_eq!(m2, m);
        let missing = read_file(&dir.join("missing.bvh"), &ReadOptions::default());
        assert!(matches!(missing, Err(Error::Io { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
