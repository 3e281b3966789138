//! A TOML 1.1 reader that keeps each value with its span and little else.
//!
//! Scenes with long inline element lists are the largest TOML files blobby meets. A
//! general TOML library keeps every token and parse event of the text before it builds its
//! tree (about 50 bytes for each byte of a list of balls); this reader goes from the text
//! to the tree in one pass, borrows every string and key that has no escape from the text,
//! and stores spans as two `u32`s, so that the tree takes about 6 times the text.
//!
//! It reads all of TOML 1.1: the four string forms with every escape (`\e` and `\xHH`
//! included), integers in four bases, floats with `inf` and `nan`, the four datetime forms
//! (checked, but kept only as a marker: no scene key takes one), arrays, inline tables that
//! may span lines and end in a comma, dotted keys, `[table]` and `[[array]]` headers, and
//! the rules on what may be defined twice. Nesting is limited to [`MAX_DEPTH`] levels, so
//! that neither reading nor dropping a hostile file can exhaust the stack.

use std::borrow::Cow;
use std::collections::HashMap;
use std::ops::Range;

/// Deepest nesting of tables and arrays a document may have.
pub(super) const MAX_DEPTH: usize = 128;

/// Tables with more entries than this have their keys in a hash index while they are read
/// (small ones are searched in order).
const INDEX_FROM: usize = 8;

/// Byte range of a value (or of a table's header) in the text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Span {
    pub start: u32,
    pub end: u32,
}

impl Span {
    fn new(r: Range<usize>) -> Span {
        Span {
            start: r.start as u32,
            end: r.end as u32,
        }
    }

    pub fn range(self) -> Range<usize> {
        self.start as usize..self.end as usize
    }
}

/// A value and where it is written.
#[derive(Debug)]
pub(super) struct Item {
    pub value: Value,
    pub span: Span,
}

#[derive(Debug)]
pub(super) enum Value {
    String(Str),
    Integer(i64),
    Float(f64),
    Boolean(bool),
    /// A valid offset or local date-time, date or time (its value is not kept).
    Datetime,
    /// An array written as `[...]`: closed.
    Array(Vec<Item>),
    /// An array of tables written as `[[header]]`s: more may be appended.
    Tables(Vec<Item>),
    Table(Table),
}

#[derive(Debug)]
pub(super) struct Table {
    pub entries: Vec<Entry>,
    kind: Kind,
    /// The reader's index of this table's keys, once it has more than [`INDEX_FROM`].
    index: u32,
}

#[derive(Debug)]
pub(super) struct Entry {
    pub key: Str,
    pub key_span: Span,
    pub item: Item,
}

/// How a table came to be, which says what may still be added to it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    /// Named on the way to a header's table (`a` in `[a.b]`): a header may still define it.
    Implicit,
    /// Defined by its own header (or an element of an array of tables, or the root).
    Header,
    /// Made by a dotted key (`a` in `a.b = 1`): only dotted keys of its section add to it.
    Dotted,
    /// An inline table: closed.
    Inline,
}

const NO_INDEX: u32 = u32::MAX;

impl Table {
    fn new(kind: Kind) -> Table {
        Table {
            entries: Vec::new(),
            kind,
            index: NO_INDEX,
        }
    }
}

/// A string of the document: a range of the text, or one with escapes, decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Str(Span);

/// A document read: the root table, and what its strings refer to.
#[derive(Debug)]
pub(super) struct Document<'a> {
    /// The root table, as the value of an item that spans nothing.
    root: Item,
    text: &'a str,
    decoded: Vec<Box<str>>,
}

impl<'a> Document<'a> {
    pub fn root_item(&self) -> &Item {
        &self.root
    }

    /// Bytes the tree holds on the heap (not counting the allocator's own overhead).
    #[cfg(test)]
    pub fn heap_bytes(&self) -> usize {
        fn value(v: &Value) -> usize {
            match v {
                Value::Array(a) | Value::Tables(a) => {
                    a.capacity() * size_of::<Item>()
                        + a.iter().map(|i| value(&i.value)).sum::<usize>()
                }
                Value::Table(t) => {
                    t.entries.capacity() * size_of::<Entry>()
                        + t.entries
                            .iter()
                            .map(|e| value(&e.item.value))
                            .sum::<usize>()
                }
                _ => 0,
            }
        }
        value(&self.root.value) + self.decoded.iter().map(|d| d.len()).sum::<usize>()
    }

    pub fn str(&self, s: Str) -> &str {
        resolve(self.text, &self.decoded, s)
    }

    /// The item at `key` of `table`.
    pub fn get<'t>(&self, table: &'t Table, key: &str) -> Option<&'t Item> {
        table
            .entries
            .iter()
            .find(|e| self.str(e.key) == key)
            .map(|e| &e.item)
    }
}

fn resolve<'s>(text: &'s str, decoded: &'s [Box<str>], s: Str) -> &'s str {
    if s.0.start == NO_INDEX {
        &decoded[s.0.end as usize]
    } else {
        &text[s.0.range()]
    }
}

impl Value {
    /// The value's type, as an error message names it.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::String(_) => "string",
            Value::Integer(_) => "integer",
            Value::Float(_) => "float",
            Value::Boolean(_) => "boolean",
            Value::Datetime => "datetime",
            Value::Array(_) | Value::Tables(_) => "array",
            Value::Table(_) => "table",
        }
    }
}

/// A syntax error: a message, and the byte offset it points at.
#[derive(Debug)]
pub(super) struct Error {
    pub at: usize,
    pub message: String,
}

/// Reads `text` as a TOML 1.1 document.
pub(super) fn parse(text: &str) -> Result<Document<'_>, Error> {
    if text.len() >= u32::MAX as usize {
        return Err(Error {
            at: 0,
            message: "the document is 4 GiB or longer, more than a scene may be".to_string(),
        });
    }
    let mut r = Reader {
        text,
        b: text.as_bytes(),
        pos: 0,
        scratch: Vec::new(),
        depth: 0,
        decoded: Vec::new(),
        indexes: Vec::new(),
    };
    let root = r.document()?;
    Ok(Document {
        root: Item {
            value: Value::Table(root),
            span: Span { start: 0, end: 0 },
        },
        text,
        decoded: r.decoded,
    })
}

/// One step from a table to the table of the current section.
#[derive(Clone, Copy)]
struct Step(usize);

struct Reader<'a> {
    text: &'a str,
    b: &'a [u8],
    pos: usize,
    /// Items of the arrays being read, innermost last.
    scratch: Vec<Item>,
    /// Strings with escapes, decoded.
    decoded: Vec<Box<str>>,
    /// Keys of the tables past [`INDEX_FROM`] entries.
    indexes: Vec<HashMap<Box<str>, usize>>,
    /// Nesting of the value being read (header keys, dotted keys, arrays, inline tables).
    depth: usize,
}

type Key = (Str, Span);

impl<'a> Reader<'a> {
    /// A string read, as the tree keeps it.
    fn intern(&mut self, s: Cow<'a, str>) -> Str {
        match s {
            Cow::Borrowed(b) => {
                let start = b.as_ptr() as usize - self.text.as_ptr() as usize;
                Str(Span::new(start..start + b.len()))
            }
            Cow::Owned(o) => {
                self.decoded.push(o.into_boxed_str());
                Str(Span {
                    start: NO_INDEX,
                    end: (self.decoded.len() - 1) as u32,
                })
            }
        }
    }

    fn s(&self, s: Str) -> &str {
        resolve(self.text, &self.decoded, s)
    }

    fn find(&self, table: &Table, key: Str) -> Option<usize> {
        let key = self.s(key);
        if table.index != NO_INDEX {
            return self.indexes[table.index as usize].get(key).copied();
        }
        table.entries.iter().position(|e| self.s(e.key) == key)
    }

    fn push(
        &mut self,
        table: &mut Table,
        key: Str,
        key_span: Span,
        value: Value,
        span: Span,
    ) -> usize {
        let i = table.entries.len();
        if table.index != NO_INDEX {
            let k: Box<str> = self.s(key).into();
            self.indexes[table.index as usize].insert(k, i);
        } else if i == INDEX_FROM {
            let mut index: HashMap<Box<str>, usize> = HashMap::new();
            for (j, e) in table.entries.iter().enumerate() {
                index.insert(self.s(e.key).into(), j);
            }
            index.insert(self.s(key).into(), i);
            table.index = self.indexes.len() as u32;
            self.indexes.push(index);
        }
        table.entries.push(Entry {
            key,
            key_span,
            item: Item { value, span },
        });
        i
    }

    fn err<T>(&self, at: usize, message: impl Into<String>) -> Result<T, Error> {
        Err(Error {
            at,
            message: message.into(),
        })
    }

    fn peek(&self) -> Option<u8> {
        self.b.get(self.pos).copied()
    }

    fn peek_at(&self, k: usize) -> Option<u8> {
        self.b.get(self.pos + k).copied()
    }

    fn eat(&mut self, c: u8) -> bool {
        if self.peek() == Some(c) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn starts_with(&self, s: &[u8]) -> bool {
        self.b[self.pos..].starts_with(s)
    }

    /// The character at the cursor, for messages.
    fn found(&self) -> String {
        match self.text[self.pos..].chars().next() {
            None => "the end of the file".to_string(),
            Some('\n') => "a line end".to_string(),
            Some('\r') if self.peek_at(1) == Some(b'\n') => "a line end".to_string(),
            Some('\r') => "a carriage return without a line feed".to_string(),
            Some(c) => format!("{c:?}"),
        }
    }

    /// The error for control character `c` at the cursor, inside `what`.
    fn control<T>(&self, c: u8, what: &str) -> Result<T, Error> {
        self.err(
            self.pos,
            format!(
                "control character {:?} in {what} (only tab may be written as it is; in a \
                 \"...\" string write an escape such as \\u{:04X})",
                c as char, c
            ),
        )
    }

    fn deeper(&mut self, by: usize, at: usize) -> Result<(), Error> {
        self.depth += by;
        if self.depth > MAX_DEPTH {
            return self.err(
                at,
                format!("tables and arrays are nested more than {MAX_DEPTH} levels deep"),
            );
        }
        Ok(())
    }

    fn skip_ws(&mut self) {
        while matches!(self.peek(), Some(b' ' | b'\t')) {
            self.pos += 1;
        }
    }

    /// A comment, if one starts at the cursor (up to its line end).
    fn comment(&mut self) -> Result<(), Error> {
        if !self.eat(b'#') {
            return Ok(());
        }
        while let Some(c) = self.peek() {
            match c {
                b'\n' => break,
                b'\r' if self.peek_at(1) == Some(b'\n') => break,
                b'\t' => {}
                0..=0x1f | 0x7f => {
                    return self.control(c, "a comment");
                }
                _ => {}
            }
            self.pos += 1;
        }
        Ok(())
    }

    /// A line end (LF or CRLF), if one is at the cursor.
    fn newline(&mut self) -> bool {
        if self.eat(b'\n') {
            true
        } else if self.starts_with(b"\r\n") {
            self.pos += 2;
            true
        } else {
            false
        }
    }

    /// Spaces, comments and line ends (inside arrays and inline tables).
    fn skip_blank(&mut self) -> Result<(), Error> {
        loop {
            self.skip_ws();
            self.comment()?;
            if !self.newline() {
                return Ok(());
            }
        }
    }

    /// What may end a line: spaces, a comment, then a line end or the end of the file.
    fn end_of_line(&mut self, after: &str) -> Result<(), Error> {
        self.skip_ws();
        self.comment()?;
        if self.pos == self.b.len() || self.newline() {
            return Ok(());
        }
        self.err(
            self.pos,
            format!("expected a line end after {after}, found {}", self.found()),
        )
    }

    fn document(&mut self) -> Result<Table, Error> {
        let mut root = Table::new(Kind::Header);
        let mut section: Vec<Step> = Vec::new();
        let mut section_depth = 0;
        loop {
            self.skip_ws();
            match self.peek() {
                None => break,
                Some(b'#') => self.end_of_line("a comment")?,
                Some(b'\n' | b'\r') => self.end_of_line("a blank line")?,
                Some(b'[') => {
                    let start = self.pos;
                    let array = self.starts_with(b"[[");
                    self.pos += if array { 2 } else { 1 };
                    self.skip_ws();
                    let keys = self.key()?;
                    self.skip_ws();
                    let close: &[u8] = if array { b"]]" } else { b"]" };
                    if !self.starts_with(close) {
                        let want = if array { "`]]`" } else { "`]`" };
                        // `[[name]`: point past the one `]` there is.
                        let at = self.pos + usize::from(array && self.peek() == Some(b']'));
                        return self.err(
                            at,
                            format!(
                                "expected {want} to close the table header, found {}",
                                self.found()
                            ),
                        );
                    }
                    self.pos += close.len();
                    let span = Span::new(start..self.pos);
                    self.depth = 0;
                    self.deeper(keys.len(), start)?;
                    section_depth = keys.len();
                    // The section before is complete: give back its table's spare room.
                    walk(&mut root, &section).entries.shrink_to_fit();
                    section = self.header(&mut root, &keys, array, span)?;
                    self.end_of_line("a table header")?;
                }
                Some(_) => {
                    self.depth = section_depth;
                    let table = walk(&mut root, &section);
                    self.keyval(table)?;
                    self.end_of_line("a value")?;
                }
            }
        }
        shrink(&mut root);
        Ok(root)
    }

    /// A key: one or more simple keys joined by dots.
    fn key(&mut self) -> Result<Vec<Key>, Error> {
        let mut keys = vec![self.simple_key()?];
        loop {
            let save = self.pos;
            self.skip_ws();
            if !self.eat(b'.') {
                self.pos = save;
                return Ok(keys);
            }
            self.skip_ws();
            keys.push(self.simple_key()?);
            if keys.len() > MAX_DEPTH {
                return self.err(save, format!("a key of more than {MAX_DEPTH} parts"));
            }
        }
    }

    fn simple_key(&mut self) -> Result<Key, Error> {
        let start = self.pos;
        match self.peek() {
            Some(b'"') => {
                if self.starts_with(b"\"\"\"") {
                    return self.err(start, "a key cannot be a multi-line string");
                }
                let s = self.basic_string()?;
                Ok((self.intern(s), Span::new(start..self.pos)))
            }
            Some(b'\'') => {
                if self.starts_with(b"'''") {
                    return self.err(start, "a key cannot be a multi-line string");
                }
                let s = self.literal_string()?;
                Ok((self.intern(s), Span::new(start..self.pos)))
            }
            _ => {
                while matches!(self.peek(), Some(c) if c.is_ascii_alphanumeric() || c == b'_' || c == b'-')
                {
                    self.pos += 1;
                }
                if self.pos == start {
                    return self.err(
                        start,
                        format!(
                            "expected a key (letters, digits, `_` and `-`, or a quoted \
                             string), found {}",
                            self.found()
                        ),
                    );
                }
                let span = Span::new(start..self.pos);
                Ok((Str(span), span))
            }
        }
    }

    /// `key = value` into `table`.
    fn keyval(&mut self, table: &mut Table) -> Result<(), Error> {
        let keys = self.key()?;
        self.skip_ws();
        if !self.eat(b'=') {
            return self.err(
                self.pos,
                format!("expected `=` after the key, found {}", self.found()),
            );
        }
        self.skip_ws();
        let depth = self.depth;
        self.deeper(keys.len(), keys[0].1.start as usize)?;
        let item = self.value()?;
        self.depth = depth;
        self.insert(table, keys, item)
    }

    /// Puts `item` at the dotted key `keys` of `table`, making the tables on the way.
    fn insert(
        &mut self,
        mut table: &mut Table,
        mut keys: Vec<Key>,
        item: Item,
    ) -> Result<(), Error> {
        let (last, last_span) = keys.pop().expect("a key has a part");
        for (k, span) in keys {
            let i = match self.find(table, k) {
                Some(i) => i,
                None => self.push(table, k, span, Value::Table(Table::new(Kind::Dotted)), span),
            };
            let entry = &table.entries[i];
            let refusal = match &entry.item.value {
                Value::Table(t) if t.kind == Kind::Dotted => None,
                Value::Table(t) if t.kind == Kind::Inline => Some(format!(
                    "cannot add to `{}`: an inline table is closed",
                    self.s(entry.key)
                )),
                Value::Table(_) | Value::Tables(_) => Some(format!(
                    "cannot add to the table `{}` with a dotted key: it is defined by a \
                     [header]",
                    self.s(entry.key)
                )),
                v => Some(format!(
                    "`{}` is already {} {}, not a table",
                    self.s(entry.key),
                    article(v.type_name()),
                    v.type_name()
                )),
            };
            if let Some(m) = refusal {
                return self.err(span.start as usize, m);
            }
            table = match &mut table.entries[i].item.value {
                Value::Table(t) => t,
                _ => unreachable!("checked above"),
            };
        }
        if self.find(table, last).is_some() {
            return self.err(
                last_span.start as usize,
                format!("duplicate key `{}`", self.s(last)),
            );
        }
        self.push(table, last, last_span, item.value, item.span);
        Ok(())
    }

    /// Makes (or finds) the table of a `[header]` or `[[header]]`; returns the path to it.
    fn header(
        &mut self,
        root: &mut Table,
        keys: &[Key],
        array: bool,
        span: Span,
    ) -> Result<Vec<Step>, Error> {
        let mut path = Vec::with_capacity(keys.len());
        let mut table = root;
        let (last, on_the_way) = keys.split_last().expect("a key has a part");
        for (k, kspan) in on_the_way {
            let i = match self.find(table, *k) {
                Some(i) => i,
                None => self.push(
                    table,
                    *k,
                    *kspan,
                    Value::Table(Table::new(Kind::Implicit)),
                    span,
                ),
            };
            path.push(Step(i));
            let entry = &table.entries[i];
            let refusal = match &entry.item.value {
                Value::Table(t) if t.kind != Kind::Inline => None,
                Value::Tables(_) => None,
                Value::Table(_) => Some("an inline table, which is closed".to_string()),
                Value::Array(_) => Some("an array value, which is closed".to_string()),
                v => Some(format!("{} {}", article(v.type_name()), v.type_name())),
            };
            if let Some(what) = refusal {
                return self.err(
                    kspan.start as usize,
                    format!(
                        "cannot define a table under `{}`: it is {what}",
                        self.s(entry.key)
                    ),
                );
            }
            table = walk(table, &[Step(i)]);
        }
        let (k, kspan) = last;
        let found = self.find(table, *k);
        if array {
            let new_table = || Item {
                value: Value::Table(Table::new(Kind::Header)),
                span,
            };
            let i = match found {
                None => self.push(table, *k, *kspan, Value::Tables(vec![new_table()]), span),
                Some(i) => {
                    match &mut table.entries[i].item.value {
                        Value::Tables(items) => items.push(new_table()),
                        v => {
                            let what = match v {
                                Value::Array(_) => "an array value, which is closed".to_string(),
                                v => {
                                    format!("already {} {}", article(v.type_name()), v.type_name())
                                }
                            };
                            return self.err(
                                kspan.start as usize,
                                format!("cannot append a table to `{}`: it is {what}", self.s(*k)),
                            );
                        }
                    }
                    i
                }
            };
            path.push(Step(i));
            return Ok(path);
        }
        let i = match found {
            None => self.push(
                table,
                *k,
                *kspan,
                Value::Table(Table::new(Kind::Header)),
                span,
            ),
            Some(i) => {
                let entry = &mut table.entries[i];
                match &mut entry.item.value {
                    Value::Table(t) if t.kind == Kind::Implicit => {
                        t.kind = Kind::Header;
                        entry.item.span = span;
                    }
                    Value::Table(t) if t.kind == Kind::Dotted => {
                        return self.err(
                            kspan.start as usize,
                            format!(
                                "the table `{}` is already defined by dotted keys",
                                self.s(*k)
                            ),
                        );
                    }
                    Value::Table(_) => {
                        return self.err(
                            kspan.start as usize,
                            format!("the table `{}` is defined twice", self.s(*k)),
                        );
                    }
                    v => {
                        return self.err(
                            kspan.start as usize,
                            format!(
                                "`{}` is already {} {}, not a table",
                                self.s(*k),
                                article(v.type_name()),
                                v.type_name()
                            ),
                        );
                    }
                }
                i
            }
        };
        path.push(Step(i));
        Ok(path)
    }

    fn value(&mut self) -> Result<Item, Error> {
        let start = self.pos;
        let value = match self.peek() {
            Some(b'"') => {
                let s = if self.starts_with(b"\"\"\"") {
                    self.multiline_basic()?
                } else {
                    self.basic_string()?
                };
                Value::String(self.intern(s))
            }
            Some(b'\'') => {
                let s = if self.starts_with(b"'''") {
                    self.multiline_literal()?
                } else {
                    self.literal_string()?
                };
                Value::String(self.intern(s))
            }
            Some(b'[') => self.array()?,
            Some(b'{') => self.inline_table()?,
            Some(b't') if self.starts_with(b"true") => {
                self.pos += 4;
                Value::Boolean(true)
            }
            Some(b'f') if self.starts_with(b"false") => {
                self.pos += 5;
                Value::Boolean(false)
            }
            Some(b'0'..=b'9' | b'+' | b'-' | b'i' | b'n') => self.number_or_date()?,
            _ => {
                return self.err(start, format!("expected a value, found {}", self.found()));
            }
        };
        if let Some(c) = self.peek() {
            if c.is_ascii_alphanumeric() || c == b'_' || c == b'.' {
                return self.err(
                    start,
                    format!(
                        "invalid value `{}`",
                        token(&self.text[start..])
                            .chars()
                            .take(40)
                            .collect::<String>()
                    ),
                );
            }
        }
        Ok(Item {
            value,
            span: Span::new(start..self.pos),
        })
    }

    fn array(&mut self) -> Result<Value, Error> {
        let start = self.pos;
        self.pos += 1;
        self.deeper(1, start)?;
        let first = self.scratch.len();
        loop {
            self.skip_blank()?;
            if self.eat(b']') {
                break;
            }
            let item = self.value()?;
            self.scratch.push(item);
            if self.separator(b']', "the array")? {
                break;
            }
        }
        self.depth -= 1;
        let items: Vec<Item> = self.scratch.drain(first..).collect();
        if first == 0 && self.scratch.capacity() > 4096 {
            // Not to keep a long list's room for the rest of the document.
            self.scratch = Vec::new();
        }
        Ok(Value::Array(items))
    }

    /// After an item of an array or inline table: `close` (true) or a comma (false).
    fn separator(&mut self, close: u8, inside: &str) -> Result<bool, Error> {
        let after = self.pos;
        self.skip_blank()?;
        if self.eat(close) {
            return Ok(true);
        }
        if self.eat(b',') {
            return Ok(false);
        }
        // At the end of the file, the place to point at is the end of the last item.
        let at = if self.pos == self.b.len() {
            after
        } else {
            self.pos
        };
        self.err(
            at,
            format!(
                "expected `,` or `{}` in {inside}, found {}",
                close as char,
                self.found()
            ),
        )
    }

    fn inline_table(&mut self) -> Result<Value, Error> {
        let start = self.pos;
        self.pos += 1;
        self.deeper(1, start)?;
        let mut table = Table::new(Kind::Inline);
        self.skip_blank()?;
        if !self.eat(b'}') {
            loop {
                self.keyval(&mut table)?;
                if self.separator(b'}', "the inline table")? {
                    break;
                }
                self.skip_blank()?;
                if self.eat(b'}') {
                    break;
                }
            }
        }
        self.depth -= 1;
        // An inline table is closed, and so are the tables its dotted keys made.
        table.entries.shrink_to_fit();
        if table.index != NO_INDEX {
            self.indexes[table.index as usize] = HashMap::new();
            table.index = NO_INDEX;
        }
        Ok(Value::Table(table))
    }

    /// A `"..."` string (the cursor on its quote).
    fn basic_string(&mut self) -> Result<Cow<'a, str>, Error> {
        self.pos += 1;
        let start = self.pos;
        let mut owned: Option<String> = None;
        loop {
            let Some(c) = self.peek() else {
                return self.err(self.pos, "unterminated string (it needs a closing `\"`)");
            };
            match c {
                b'"' => {
                    let end = self.pos;
                    self.pos += 1;
                    return Ok(match owned {
                        Some(s) => Cow::Owned(s),
                        None => Cow::Borrowed(&self.text[start..end]),
                    });
                }
                b'\\' => {
                    let s = owned.get_or_insert_with(|| self.text[start..self.pos].to_string());
                    let ch = escape(self.b, &mut self.pos)
                        .map_err(|(at, m)| Error { at, message: m })?;
                    s.push(ch);
                }
                b'\n' | b'\r' => {
                    return self.err(
                        self.pos,
                        "unterminated string: a \"...\" string ends on its line (\"\"\"...\"\"\" \
                         strings may span lines)",
                    );
                }
                b'\t' => self.take_char(&mut owned),
                0..=0x1f | 0x7f => {
                    return self.control(c, "a string");
                }
                _ => self.take_char(&mut owned),
            }
        }
    }

    /// Moves past one character, copying it into `owned` if there is one.
    fn take_char(&mut self, owned: &mut Option<String>) {
        let ch = self.text[self.pos..]
            .chars()
            .next()
            .expect("not at the end");
        self.pos += ch.len_utf8();
        if let Some(s) = owned {
            s.push(ch);
        }
    }

    fn multiline_basic(&mut self) -> Result<Cow<'a, str>, Error> {
        let open = self.pos;
        self.pos += 3;
        self.newline();
        let start = self.pos;
        let mut owned: Option<String> = None;
        loop {
            let Some(c) = self.peek() else {
                return self.err(open, "unterminated string (it needs a closing `\"\"\"`)");
            };
            match c {
                b'"' if self.starts_with(b"\"\"\"") => {
                    let run = self.b[self.pos..]
                        .iter()
                        .take_while(|&&q| q == b'"')
                        .count();
                    if run > 5 {
                        return self.err(self.pos, "more than five `\"` in a row end a string");
                    }
                    let end = self.pos + run - 3;
                    let text = &self.text[self.pos..end];
                    self.pos += run;
                    return Ok(match owned {
                        Some(mut s) => {
                            s.push_str(text);
                            Cow::Owned(s)
                        }
                        None => Cow::Borrowed(&self.text[start..end]),
                    });
                }
                b'\\' => {
                    let s = owned.get_or_insert_with(|| self.text[start..self.pos].to_string());
                    // A backslash that ends a line trims the white space after it.
                    let mut p = self.pos + 1;
                    while matches!(self.b.get(p), Some(b' ' | b'\t')) {
                        p += 1;
                    }
                    if matches!(self.b.get(p), Some(b'\n')) || self.b[p..].starts_with(b"\r\n") {
                        self.pos = p;
                        loop {
                            self.skip_ws();
                            if !self.newline() {
                                break;
                            }
                        }
                        continue;
                    }
                    let ch = escape(self.b, &mut self.pos)
                        .map_err(|(at, m)| Error { at, message: m })?;
                    s.push(ch);
                }
                b'\n' => {
                    self.pos += 1;
                    if let Some(s) = &mut owned {
                        s.push('\n');
                    }
                }
                b'\r' if self.peek_at(1) == Some(b'\n') => {
                    self.pos += 2;
                    if let Some(s) = &mut owned {
                        s.push_str("\r\n");
                    }
                }
                b'\t' => self.take_char(&mut owned),
                0..=0x1f | 0x7f => {
                    return self.control(c, "a string");
                }
                _ => self.take_char(&mut owned),
            }
        }
    }

    fn literal_string(&mut self) -> Result<Cow<'a, str>, Error> {
        self.pos += 1;
        let start = self.pos;
        loop {
            match self.peek() {
                None | Some(b'\n' | b'\r') => {
                    return self.err(
                        self.pos,
                        "unterminated string: a '...' string ends on its line ('''...''' \
                         strings may span lines)",
                    );
                }
                Some(b'\'') => {
                    let s = &self.text[start..self.pos];
                    self.pos += 1;
                    return Ok(Cow::Borrowed(s));
                }
                Some(b'\t') => self.pos += 1,
                Some(c @ (0..=0x1f | 0x7f)) => {
                    return self.control(c, "a string");
                }
                Some(_) => self.pos += 1,
            }
        }
    }

    fn multiline_literal(&mut self) -> Result<Cow<'a, str>, Error> {
        let open = self.pos;
        self.pos += 3;
        self.newline();
        let start = self.pos;
        loop {
            match self.peek() {
                None => {
                    return self.err(open, "unterminated string (it needs a closing `'''`)");
                }
                Some(b'\'') if self.starts_with(b"'''") => {
                    let run = self.b[self.pos..]
                        .iter()
                        .take_while(|&&q| q == b'\'')
                        .count();
                    if run > 5 {
                        return self.err(self.pos, "more than five `'` in a row end a string");
                    }
                    let end = self.pos + run - 3;
                    self.pos += run;
                    return Ok(Cow::Borrowed(&self.text[start..end]));
                }
                Some(b'\n' | b'\t') => self.pos += 1,
                Some(b'\r') if self.peek_at(1) == Some(b'\n') => self.pos += 2,
                Some(c @ (0..=0x1f | 0x7f)) => {
                    return self.control(c, "a string");
                }
                Some(_) => self.pos += 1,
            }
        }
    }

    fn number_or_date(&mut self) -> Result<Value, Error> {
        let start = self.pos;
        let rest = &self.b[start..];
        let digits = |r: &[u8], n: usize| r.len() >= n && r[..n].iter().all(u8::is_ascii_digit);
        if digits(rest, 4) && rest.get(4) == Some(&b'-') {
            return self.datetime(start);
        }
        if digits(rest, 2) && rest.get(2) == Some(&b':') {
            let end = time(self.b, start).map_err(|(at, m)| Error { at, message: m })?;
            self.pos = end;
            return Ok(Value::Datetime);
        }
        let tok = token(&self.text[start..]);
        self.pos = start + tok.len();
        number(tok).map_err(|m| Error {
            at: start,
            message: m,
        })
    }

    fn datetime(&mut self, start: usize) -> Result<Value, Error> {
        let b = self.b;
        let bad = |m: &str| Error {
            at: start,
            message: format!("invalid date `{}`: {m}", token(&self.text[start..])),
        };
        let num = |from: usize, n: usize| -> Option<u32> {
            let s = b.get(from..from + n)?;
            if !s.iter().all(u8::is_ascii_digit) {
                return None;
            }
            Some(s.iter().fold(0, |a, &d| a * 10 + (d - b'0') as u32))
        };
        let year = num(start, 4).ok_or_else(|| bad("expected YYYY-MM-DD"))?;
        let month = match (b.get(start + 7), num(start + 5, 2)) {
            (Some(b'-'), Some(m)) => m,
            _ => return Err(bad("expected YYYY-MM-DD")),
        };
        let day = num(start + 8, 2).ok_or_else(|| bad("expected YYYY-MM-DD"))?;
        if !(1..=12).contains(&month) {
            return Err(bad("the month is not 01 to 12"));
        }
        let leap = year % 4 == 0 && (year % 100 != 0 || year % 400 == 0);
        let days = [
            31,
            if leap { 29 } else { 28 },
            31,
            30,
            31,
            30,
            31,
            31,
            30,
            31,
            30,
            31,
        ];
        if day < 1 || day > days[month as usize - 1] {
            return Err(bad("no such day in that month"));
        }
        let mut p = start + 10;
        let time_follows = |q: usize| {
            b.get(q..q + 3)
                .is_some_and(|t| t[0].is_ascii_digit() && t[1].is_ascii_digit() && t[2] == b':')
        };
        match b.get(p) {
            Some(b'T' | b't') => {}
            Some(b' ') if time_follows(p + 1) => {}
            _ => {
                self.pos = p;
                return Ok(Value::Datetime);
            }
        }
        p = time(b, p + 1).map_err(|(at, m)| Error { at, message: m })?;
        match b.get(p) {
            Some(b'Z' | b'z') => p += 1,
            Some(b'+' | b'-') => {
                let h = num(p + 1, 2);
                let m = num(p + 4, 2);
                match (h, b.get(p + 3), m) {
                    (Some(h), Some(b':'), Some(m)) if h < 24 && m < 60 => p += 6,
                    _ => {
                        return Err(Error {
                            at: p,
                            message: "invalid time offset: expected Z or +HH:MM or -HH:MM"
                                .to_string(),
                        });
                    }
                }
            }
            _ => {}
        }
        self.pos = p;
        Ok(Value::Datetime)
    }
}

/// Gives back the spare room of the arrays of tables and the tables that headers made
/// (the others are made at their final size).
fn shrink(table: &mut Table) {
    table.entries.shrink_to_fit();
    for e in &mut table.entries {
        match &mut e.item.value {
            Value::Table(t) if t.kind != Kind::Inline => shrink(t),
            Value::Tables(items) => {
                items.shrink_to_fit();
                for item in items {
                    if let Value::Table(t) = &mut item.value {
                        shrink(t);
                    }
                }
            }
            _ => {}
        }
    }
}

/// The table at `path` from `root` (an array of tables stands for its last table).
fn walk<'t>(root: &'t mut Table, path: &[Step]) -> &'t mut Table {
    let mut table = root;
    for &Step(i) in path {
        table = match &mut table.entries[i].item.value {
            Value::Table(t) => t,
            Value::Tables(items) => match items.last_mut() {
                Some(Item {
                    value: Value::Table(t),
                    ..
                }) => t,
                _ => unreachable!("a section's path ends in tables"),
            },
            _ => unreachable!("a section's path goes through tables"),
        };
    }
    table
}

fn article(word: &str) -> &'static str {
    if word.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    }
}

/// The run of characters a number (or a misspelt value) is made of.
fn token(s: &str) -> &str {
    let n = s
        .bytes()
        .take_while(|&c| c.is_ascii_alphanumeric() || matches!(c, b'_' | b'.' | b'+' | b'-'))
        .count();
    &s[..n]
}

/// `HH:MM[:SS[.frac]]` at `p`; returns where it ends.
fn time(b: &[u8], p: usize) -> Result<usize, (usize, String)> {
    let num = |from: usize| -> Option<u32> {
        let s = b.get(from..from + 2)?;
        s.iter()
            .all(u8::is_ascii_digit)
            .then(|| (s[0] - b'0') as u32 * 10 + (s[1] - b'0') as u32)
    };
    let bad = |m: &str| Err((p, format!("invalid time: {m}")));
    let (Some(h), Some(b':'), Some(m)) = (num(p), b.get(p + 2), num(p + 3)) else {
        return bad("expected HH:MM or HH:MM:SS");
    };
    if h > 23 || m > 59 {
        return bad("the hour is not 00 to 23 or the minute not 00 to 59");
    }
    let mut q = p + 5;
    if b.get(q) == Some(&b':') {
        let Some(s) = num(q + 1) else {
            return bad("expected two digits of seconds");
        };
        if s > 60 {
            return bad("the second is not 00 to 60");
        }
        q += 3;
        if b.get(q) == Some(&b'.') {
            let n = b[q + 1..].iter().take_while(|c| c.is_ascii_digit()).count();
            if n == 0 {
                return bad("expected digits after the decimal point");
            }
            q += 1 + n;
        }
    }
    Ok(q)
}

/// The escape at `b[*p]` (a backslash); moves past it.
fn escape(b: &[u8], p: &mut usize) -> Result<char, (usize, String)> {
    let at = *p;
    let Some(&c) = b.get(at + 1) else {
        return Err((at, "unterminated string".to_string()));
    };
    let simple = match c {
        b'b' => Some('\u{8}'),
        b't' => Some('\t'),
        b'n' => Some('\n'),
        b'f' => Some('\u{c}'),
        b'r' => Some('\r'),
        b'e' => Some('\u{1b}'),
        b'"' => Some('"'),
        b'\\' => Some('\\'),
        _ => None,
    };
    if let Some(ch) = simple {
        *p = at + 2;
        return Ok(ch);
    }
    let n = match c {
        b'x' => 2,
        b'u' => 4,
        b'U' => 8,
        _ => {
            let shown = std::str::from_utf8(&b[at + 1..])
                .ok()
                .and_then(|s| s.chars().next())
                .unwrap_or('?');
            return Err((
                at,
                format!(
                    "invalid escape `\\{shown}` (the escapes are \\b \\t \\n \\f \\r \\e \\\" \\\\ \
                     \\xHH \\uHHHH \\UHHHHHHHH)"
                ),
            ));
        }
    };
    let hex = b
        .get(at + 2..at + 2 + n)
        .filter(|h| h.iter().all(u8::is_ascii_hexdigit));
    let Some(hex) = hex else {
        return Err((
            at,
            format!("the escape \\{} needs {n} hex digits", c as char),
        ));
    };
    let code = hex.iter().fold(0u32, |a, &d| {
        a * 16 + (d as char).to_digit(16).expect("hex digit")
    });
    let Some(ch) = char::from_u32(code) else {
        return Err((
            at,
            format!("the escape is not a Unicode scalar value: {code:X}"),
        ));
    };
    *p = at + 2 + n;
    Ok(ch)
}

/// `s` without underscores, if every underscore stands between two digits (of `radix`).
fn digits_of(s: &str, radix: u32) -> Option<String> {
    let b = s.as_bytes();
    if b.is_empty() {
        return None;
    }
    for (i, &c) in b.iter().enumerate() {
        if c == b'_' {
            let around = |j: Option<usize>| {
                j.and_then(|j| b.get(j))
                    .is_some_and(|&d| (d as char).is_digit(radix))
            };
            if !around(i.checked_sub(1)) || !around(Some(i + 1)) {
                return None;
            }
        } else if !(c as char).is_digit(radix) {
            return None;
        }
    }
    Some(s.replace('_', ""))
}

/// An integer or float token.
fn number(tok: &str) -> Result<Value, String> {
    let bad = || {
        Err(format!(
            "invalid number `{}`",
            tok.chars().take(40).collect::<String>()
        ))
    };
    let (sign, body) = match tok.as_bytes().first() {
        Some(b'+') => ("", &tok[1..]),
        Some(b'-') => ("-", &tok[1..]),
        _ => ("", tok),
    };
    match body {
        "inf" => {
            return Ok(Value::Float(if sign == "-" {
                f64::NEG_INFINITY
            } else {
                f64::INFINITY
            }));
        }
        "nan" => return Ok(Value::Float(if sign == "-" { -f64::NAN } else { f64::NAN })),
        _ => {}
    }
    for (prefix, radix) in [("0x", 16), ("0o", 8), ("0b", 2)] {
        if let Some(d) = body.strip_prefix(prefix) {
            if body.len() != tok.len() {
                return Err(format!("a {prefix} integer cannot have a sign: `{tok}`"));
            }
            let Some(d) = digits_of(d, radix) else {
                return bad();
            };
            return i64::from_str_radix(&d, radix)
                .map(Value::Integer)
                .map_err(|_| format!("the integer `{tok}` is out of the 64-bit range"));
        }
    }
    // Decimal: an integer part, then an optional fraction and an optional exponent.
    let (mantissa, exponent) = match body.find(['e', 'E']) {
        Some(i) => (&body[..i], Some(&body[i + 1..])),
        None => (body, None),
    };
    let (int, frac) = match mantissa.find('.') {
        Some(i) => (&mantissa[..i], Some(&mantissa[i + 1..])),
        None => (mantissa, None),
    };
    let Some(int_digits) = digits_of(int, 10) else {
        return bad();
    };
    if int_digits.len() > 1 && int_digits.starts_with('0') {
        return Err(format!("leading zeros are not allowed: `{tok}`"));
    }
    let frac_digits = match frac {
        Some(f) => match digits_of(f, 10) {
            Some(d) => Some(d),
            None => return bad(),
        },
        None => None,
    };
    let exp_digits = match exponent {
        Some(e) => {
            let (esign, e) = match e.as_bytes().first() {
                Some(b'+') => ("", &e[1..]),
                Some(b'-') => ("-", &e[1..]),
                _ => ("", e),
            };
            match digits_of(e, 10) {
                Some(d) => Some(format!("{esign}{d}")),
                None => return bad(),
            }
        }
        None => None,
    };
    if frac_digits.is_none() && exp_digits.is_none() {
        return format!("{sign}{int_digits}")
            .parse::<i64>()
            .map(Value::Integer)
            .map_err(|_| format!("the integer `{tok}` is out of the 64-bit range"));
    }
    let mut s = format!("{sign}{int_digits}");
    if let Some(f) = frac_digits {
        s.push('.');
        s.push_str(&f);
    }
    if let Some(e) = exp_digits {
        s.push('e');
        s.push_str(&e);
    }
    match s.parse::<f64>() {
        Ok(f) if f.is_finite() => Ok(Value::Float(f)),
        Ok(_) => Err(format!(
            "the number `{tok}` is out of the 64-bit float range"
        )),
        Err(_) => bad(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tree as one canonical line: tables with sorted keys, floats by their bits.
    fn show(d: &Document, v: &Value) -> String {
        match v {
            Value::String(s) => format!("{:?}", d.str(*s)),
            Value::Integer(i) => format!("{i}"),
            Value::Float(f) if f.is_nan() => "nan".to_string(),
            Value::Float(f) => format!("{f:?}"),
            Value::Boolean(b) => format!("{b}"),
            Value::Datetime => "datetime".to_string(),
            Value::Array(a) | Value::Tables(a) => {
                let items: Vec<String> = a.iter().map(|i| show(d, &i.value)).collect();
                format!("[{}]", items.join(","))
            }
            Value::Table(t) => show_table(d, t),
        }
    }

    fn show_table(d: &Document, t: &Table) -> String {
        let mut kv: Vec<String> = t
            .entries
            .iter()
            .map(|e| format!("{:?}={}", d.str(e.key), show(d, &e.item.value)))
            .collect();
        kv.sort();
        format!("{{{}}}", kv.join(","))
    }

    fn show_toml(v: &toml::Value) -> String {
        match v {
            toml::Value::String(s) => format!("{s:?}"),
            toml::Value::Integer(i) => format!("{i}"),
            toml::Value::Float(f) if f.is_nan() => "nan".to_string(),
            toml::Value::Float(f) => format!("{f:?}"),
            toml::Value::Boolean(b) => format!("{b}"),
            toml::Value::Datetime(_) => "datetime".to_string(),
            toml::Value::Array(a) => {
                let items: Vec<String> = a.iter().map(show_toml).collect();
                format!("[{}]", items.join(","))
            }
            toml::Value::Table(t) => {
                let mut kv: Vec<String> = t
                    .iter()
                    .map(|(k, v)| format!("{k:?}={}", show_toml(v)))
                    .collect();
                kv.sort();
                format!("{{{}}}", kv.join(","))
            }
        }
    }

    /// Both readers accept `doc` with the same values, or both refuse it.
    #[track_caller]
    fn agree(doc: &str) {
        let ours = parse(doc).map(|d| show(&d, &d.root_item().value));
        let theirs = toml::from_str::<toml::Table>(doc).map(|t| show_toml(&toml::Value::Table(t)));
        match (&ours, &theirs) {
            (Ok(a), Ok(b)) => assert_eq!(a, b, "for {doc:?}"),
            (Err(_), Err(_)) => {}
            (Ok(a), Err(e)) => panic!("accepted {doc:?} as {a}, toml refuses: {e}"),
            (Err(e), Ok(b)) => panic!("refused {doc:?} ({}), toml reads {b}", e.message),
        }
    }

    const VALID: &[&str] = &[
        "",
        "# only a comment",
        "a = 1\r\nb = 2\r\n",
        "a = 1 # comment\n\n\n",
        "a = \"x\\ty\\u00e9\\U0001F600\\e\\x41\\\\\\\"\"",
        "a = 'C:\\path\\'",
        "a = \"\"\"\nline one\n  line two\\\n    joined\"\"\"",
        "a = \"\"\"\"\"quotes\"\"\"\"\"",
        "a = '''\nraw \\ text\n'''",
        "a = ''''one quote''''",
        "a = \"\"\"a \\\n\n   b\"\"\"",
        "a = \"\"",
        "\"quoted key\" = 1\n'literal key' = 2\n\"\" = 3",
        "a.b.c = 1\na.b.d = 2\na.e = 3",
        "a . b = 1",
        "1234 = 1\ntrue = 2\n-_- = 3",
        "i = [0, +17, -17, 1_000, 0xDEAD_beef, 0o755, 0b1101, 9223372036854775807, -9223372036854775808]",
        "f = [1.0, -0.01, 5e+22, 1e06, -2E-2, 6.626e-34, 224_617.445_991, 0.0, -0.0, +0.0]",
        "f = [inf, +inf, -inf, nan, +nan, -nan]",
        "b = [true, false]",
        "d = [1979-05-27T07:32:00Z, 1979-05-27T00:32:00.999999-07:00, 1979-05-27 07:32:00, 1979-05-27, 07:32:00, 00:32:00.5, 1979-05-27t07:32:00z]",
        "d = 07:32",
        "d = 1979-05-27T07:32",
        "d = 2000-02-29",
        "a = [ [1, 2], [\"a\", 'b'], [ ], [[[]]] ]",
        "a = [\n  1, # one\n  2,\n]",
        "a = [1,2,]",
        "t = { x = 1, y = { z = 2 }, w.v = 3 }",
        "t = {}",
        "t = {\n  x = 1, # comment\n  y = 2,\n}",
        "[a]\nx = 1\n[b]\ny = 2\n[a.c]\nz = 3",
        "[a.b.c]\n[a]\nx = 1",
        "[a.b.c]\nx = 1\n[a.b]\ny = 2",
        "[[p]]\nname = 'a'\n[[p]]\nname = 'b'\n[p.sub]\nk = 1\n[[p.list]]\n[[p.list]]",
        "[fruit]\napple.color = 'red'\napple.taste.sweet = true\n[fruit.apple.texture]\nsmooth = true",
        "[ a . \"b c\" ]\nx = 1",
        "[[ a ]]",
        "a = [{x = 1}, {x = 2}]",
        "k1 = 1\nk2 = 2\nk3 = 3\nk4 = 4\nk5 = 5\nk6 = 6\nk7 = 7\nk8 = 8\nk9 = 9\nk10 = 10\nk11 = 11",
        "t = {k1 = 1, k2 = 2, k3 = 3, k4 = 4, k5 = 5, k6 = 6, k7 = 7, k8 = 8, k9 = 9, k10 = 10}",
        "a = \"tab\there\"",
        "a = 'é ß 😀'\n\"ключ\" = 1",
    ];

    const INVALID: &[&str] = &[
        "a = ",
        "a",
        "= 1",
        "a = 1 b = 2",
        "a = 1\na = 2",
        "a.b = 1\na.b = 2",
        "a = 1\na.b = 2",
        "[a]\n[a]",
        "[a]\nb = 1\n[a.b]",
        "a = {}\n[a.b]",
        "a = {x = 1}\na.y = 2",
        "a = [1]\n[[a]]",
        "[[a]]\n[a]",
        "[a]\n[[a]]",
        "[a.b]\nx = 1\n[a]\nb.y = 2",
        "[a.b.c]\nz = 9\n[a]\nb.c.t = 1",
        "[fruit]\napple.color = 'red'\n[fruit.apple]",
        "[[a]\n",
        "[a]]\n",
        "[ [a]]",
        "[]",
        "a = \"unterminated",
        "a = \"new\nline\"",
        "a = 'new\nline'",
        "a = \"\\q\"",
        "a = \"\\uD800\"",
        "a = \"\\x4\"",
        "a = \"\"\"too many\"\"\"\"\"\"",
        "a = \"\u{1}\"",
        "a = 01",
        "a = +0x10",
        "a = 0x",
        "a = 1__0",
        "a = _1",
        "a = 1_",
        "a = 1.",
        "a = .5",
        "a = 1.e5",
        "a = 1e",
        "a = 9223372036854775808",
        "f = 1e400",
        "a = 0X10",
        "a = truee",
        "a = True",
        "a = nan1",
        "a = 1979-13-01",
        "a = 1979-02-30",
        "a = 1979-05-27T25:00:00",
        "a = 1979-05-27T07:32:00+25:00",
        "a = 1979-05-27T07:32:00.",
        "a = 07:60",
        "a = [1, 2",
        "a = [1 2]",
        "a = [,]",
        "a = [1,,2]",
        "a = {x = 1 y = 2}",
        "a = {,}",
        "a = {x = 1,,}",
        "a = {x = 1, x = 2}",
        "a = {x.y = 1, x.y = 2}",
        "a = 1 # \u{7f}",
        "a = 1\r",
        "\"\"\"key\"\"\" = 1",
        "a = \"a\"b",
        "a = 1979-05-27 07:32:00 x",
    ];

    #[test]
    fn agrees_with_the_toml_crate() {
        for doc in VALID {
            assert!(
                parse(doc).is_ok(),
                "refused {doc:?}: {:?}",
                parse(doc).err()
            );
            agree(doc);
        }
        for doc in INVALID {
            assert!(parse(doc).is_err(), "accepted {doc:?}");
            agree(doc);
        }
    }

    #[test]
    fn agrees_on_generated_documents() {
        // Documents put together from pieces that are valid or not on their own and in
        // combination; a fixed generator, so every run checks the same ones.
        const PIECES: &[&str] = &[
            "a = 1",
            "a.b = 2",
            "a.c = 'x'",
            "b = [1, {c = 2}]",
            "[a]",
            "[a.b]",
            "[[a]]",
            "[[a.d]]",
            "[b]",
            "[a.b.e]",
            "c = { d = 1 }",
            "[c]",
            "[c.e]",
            "d.e.f = 1",
            "[d]",
            "[d.e]",
            "[d.g]",
            "[[e]]",
            "e = 1",
            "x = 1",
            "x.y = 1",
            "\"a\" = 3",
            "'a'.\"b\" = 4",
            "[\"a\".b]",
            "# c",
            "",
        ];
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for _ in 0..4000 {
            let n = 1 + next() % 5;
            let doc: Vec<&str> = (0..n)
                .map(|_| PIECES[(next() % PIECES.len() as u64) as usize])
                .collect();
            agree(&doc.join("\n"));
        }
    }

    #[test]
    fn agrees_on_generated_values() {
        // Short random runs over the characters numbers, dates and strings are made of.
        const ALPHABETS: &[&[u8]] = &[
            b"0123456789_.eE+-xobinaf",
            b"0123456789-:.TZ +",
            b"\"'\\ntuUxe0Aab\n{}[],=#",
        ];
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for round in 0..30_000 {
            let alphabet = ALPHABETS[round % ALPHABETS.len()];
            let n = 1 + (next() % 12) as usize;
            let v: String = (0..n)
                .map(|_| alphabet[(next() % alphabet.len() as u64) as usize] as char)
                .collect();
            agree(&format!("a = {v}"));
        }
    }

    #[test]
    fn spans_point_at_values() {
        let text = "[[group]]\nname = \"a\"\nc = [1, 2.5]\n";
        let doc = parse(text).unwrap();
        let Value::Table(root) = &doc.root_item().value else {
            panic!()
        };
        let Value::Tables(groups) = &doc.get(root, "group").unwrap().value else {
            panic!()
        };
        let g = &groups[0];
        assert_eq!(&text[g.span.range()], "[[group]]");
        let Value::Table(g) = &g.value else { panic!() };
        let name = doc.get(g, "name").unwrap();
        assert_eq!(&text[name.span.range()], "\"a\"");
        let Value::String(s) = name.value else {
            panic!()
        };
        assert_eq!(doc.str(s), "a");
        let c = doc.get(g, "c").unwrap();
        assert_eq!(&text[c.span.range()], "[1, 2.5]");
        let Value::Array(c) = &c.value else { panic!() };
        assert_eq!(&text[c[1].span.range()], "2.5");
    }

    #[test]
    fn deep_nesting_is_refused_not_overflowed() {
        let deep = format!("a = {}{}", "[".repeat(100_000), "]".repeat(100_000));
        let e = parse(&deep).unwrap_err();
        assert!(e.message.contains("nested"), "{}", e.message);
        let deep = format!("a = {}1{}", "{b = ".repeat(200), "}".repeat(200));
        assert!(parse(&deep).unwrap_err().message.contains("nested"));
        let key = vec!["k"; 1000].join(".");
        assert!(parse(&format!("{key} = 1")).is_err());
        assert!(parse(&format!("[{key}]")).is_err());
        let ok = format!("a = {}{}", "[".repeat(100), "]".repeat(100));
        assert!(parse(&ok).is_ok());
    }

    /// A list of `n` balls in the two ways scenes write them.
    fn balls(n: usize, inline: bool) -> String {
        let mut text = String::from("[[group]]\nname = \"g\"\n");
        if inline {
            text.push_str("element = [\n");
        }
        for i in 0..n {
            let (x, y, z) = (
                i as f64 * 0.731 % 97.0 - 48.5,
                i as f64 * 0.377 % 89.0 - 44.5,
                3.25,
            );
            if inline {
                text.push_str(&format!(
                    "  {{ center = [{x:.3}, {y:.3}, {z:.3}], radius = 0.{} }},\n",
                    100 + i % 900
                ));
            } else {
                text.push_str(&format!(
                    "[[group.element]]\ncenter = [{x:.3}, {y:.3}, {z:.3}]\nradius = 0.{}\n",
                    100 + i % 900
                ));
            }
        }
        if inline {
            text.push_str("]\n");
        }
        text
    }

    #[test]
    fn the_tree_is_a_few_times_the_text() {
        // The issue's bound is 10 times; a general TOML reader took about 50.
        for inline in [true, false] {
            let text = balls(20_000, inline);
            let doc = parse(&text).unwrap();
            let ratio = doc.heap_bytes() as f64 / text.len() as f64;
            assert!(ratio < 6.0, "inline {inline}: {ratio:.2} bytes per byte");
        }
    }

    #[test]
    fn many_keys_are_read_in_linear_time() {
        let mut text = String::new();
        for i in 0..200_000 {
            text.push_str(&format!("k{i} = {i}\n"));
        }
        let doc = parse(&text).unwrap();
        let Value::Table(root) = &doc.root_item().value else {
            panic!()
        };
        assert_eq!(root.entries.len(), 200_000);
        text.push_str("k7 = 1\n");
        assert!(
            parse(&text)
                .unwrap_err()
                .message
                .contains("duplicate key `k7`")
        );
    }
}
