//! The layout of every JSON artefact dhcal writes ([`crate::artefact::to_json_bytes`]): objects
//! indented two spaces a level as usual, but an array of records (objects or arrays: points,
//! links, iterations, residuals) holds one record per line, written on that line, and an array
//! of plain values sits on one line (`[0.1, 0.2, 0.3]`). Large documents come out a third
//! smaller than fully indented ones and read (and diff, and grep) a record at a time.

use std::io::{self, Write};

use serde_json::ser::{CharEscape, Formatter};

/// What an open array holds, decided by its first element.
#[derive(Clone, Copy, PartialEq)]
enum Holds {
    Unknown,
    Values,
    Records,
}

#[derive(Clone, Copy)]
struct Frame {
    array: bool,
    /// Written on one line (a record, or inside one).
    inline: bool,
    holds: Holds,
    /// An object has written a member.
    has: bool,
}

/// The [`Formatter`] for that layout.
#[derive(Default)]
pub struct Layout {
    stack: Vec<Frame>,
    /// An array element is about to start: `Some(first)`, its separator not written yet (it
    /// depends on whether the element is a record).
    pending: Option<bool>,
}

impl Layout {
    /// Indent levels of the open multi-line containers.
    fn level(&self) -> usize {
        self.stack.iter().filter(|f| !f.inline).count()
    }

    fn newline<W: ?Sized + Write>(w: &mut W, level: usize) -> io::Result<()> {
        w.write_all(b"\n")?;
        for _ in 0..level {
            w.write_all(b"  ")?;
        }
        Ok(())
    }

    /// Before any value: the separator of a pending array element, now that it is known
    /// whether the element is a record (`container`).
    fn value<W: ?Sized + Write>(&mut self, w: &mut W, container: bool) -> io::Result<()> {
        let Some(first) = self.pending.take() else {
            return Ok(());
        };
        let level = self.level();
        let top = self
            .stack
            .last_mut()
            .expect("a pending element is inside an array");
        if top.holds == Holds::Unknown {
            top.holds = if container { Holds::Records } else { Holds::Values };
        }
        let one_line = top.inline || top.holds == Holds::Values;
        Self::separator(w, one_line, first, level)
    }

    /// Before a member: `, ` between members on one line; `,` and a new line otherwise.
    fn separator<W: ?Sized + Write>(w: &mut W, one_line: bool, first: bool, level: usize) -> io::Result<()> {
        match (one_line, first) {
            (true, true) => Ok(()),
            (true, false) => w.write_all(b", "),
            (false, first) => {
                if !first {
                    w.write_all(b",")?;
                }
                Self::newline(w, level)
            }
        }
    }

    fn open<W: ?Sized + Write>(&mut self, w: &mut W, array: bool) -> io::Result<()> {
        self.value(w, true)?;
        let inline = self.stack.last().is_some_and(|f| f.inline || f.array);
        self.stack.push(Frame {
            array,
            inline,
            holds: Holds::Unknown,
            has: false,
        });
        w.write_all(if array { b"[" } else { b"{" })
    }

    fn close<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        let f = self.stack.pop().expect("balanced containers");
        let multiline = !f.inline && if f.array { f.holds == Holds::Records } else { f.has };
        if multiline {
            Self::newline(w, self.level())?;
        }
        w.write_all(if f.array { b"]" } else { b"}" })
    }
}

macro_rules! scalar {
    ($($name:ident($t:ty)),* $(,)?) => {
        $(
            fn $name<W: ?Sized + Write>(&mut self, w: &mut W, v: $t) -> io::Result<()> {
                self.value(w, false)?;
                serde_json::ser::CompactFormatter.$name(w, v)
            }
        )*
    };
}

impl Formatter for Layout {
    fn write_null<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.value(w, false)?;
        w.write_all(b"null")
    }

    scalar!(
        write_bool(bool),
        write_i8(i8),
        write_i16(i16),
        write_i32(i32),
        write_i64(i64),
        write_i128(i128),
        write_u8(u8),
        write_u16(u16),
        write_u32(u32),
        write_u64(u64),
        write_u128(u128),
        write_f32(f32),
        write_f64(f64),
        write_number_str(&str),
        write_raw_fragment(&str),
    );

    fn begin_string<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.value(w, false)?;
        w.write_all(b"\"")
    }

    fn write_char_escape<W: ?Sized + Write>(&mut self, w: &mut W, e: CharEscape) -> io::Result<()> {
        serde_json::ser::CompactFormatter.write_char_escape(w, e)
    }

    fn begin_array<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.open(w, true)
    }

    fn end_array<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.close(w)
    }

    fn begin_array_value<W: ?Sized + Write>(&mut self, _w: &mut W, first: bool) -> io::Result<()> {
        self.pending = Some(first);
        Ok(())
    }

    fn end_array_value<W: ?Sized + Write>(&mut self, _w: &mut W) -> io::Result<()> {
        Ok(())
    }

    fn begin_object<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.open(w, false)
    }

    fn end_object<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.close(w)
    }

    fn begin_object_key<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> io::Result<()> {
        let level = self.level();
        let top = self.stack.last_mut().expect("a key is inside an object");
        top.has = true;
        let one_line = top.inline;
        Self::separator(w, one_line, first, level)
    }

    fn end_object_key<W: ?Sized + Write>(&mut self, _w: &mut W) -> io::Result<()> {
        Ok(())
    }

    fn begin_object_value<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        w.write_all(b": ")
    }

    fn end_object_value<W: ?Sized + Write>(&mut self, _w: &mut W) -> io::Result<()> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn layout(v: &serde_json::Value) -> String {
        let mut out = Vec::new();
        let mut ser = serde_json::Serializer::with_formatter(&mut out, Layout::default());
        serde::Serialize::serialize(v, &mut ser).unwrap();
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn records_one_per_line_values_inline() {
        let v = json!({
            "schema": "dhcal.x/1",
            "empty_list": [],
            "empty_map": {},
            "values": [1, 2.5, "a\"b", null, true],
            "points": [
                {"id": "p1", "q": [0.1, 0.2], "nested": {"a": [{"b": 1}]}},
                {"id": "p2", "q": [], "nested": {}}
            ],
            "matrix": [[1, 0], [0, 1]],
            "map": {"k": {"deep": [3]}}
        });
        let s = layout(&v);
        // (json! sorts keys.)
        let want = r#"{
  "empty_list": [],
  "empty_map": {},
  "map": {
    "k": {
      "deep": [3]
    }
  },
  "matrix": [
    [1, 0],
    [0, 1]
  ],
  "points": [
    {"id": "p1", "nested": {"a": [{"b": 1}]}, "q": [0.1, 0.2]},
    {"id": "p2", "nested": {}, "q": []}
  ],
  "schema": "dhcal.x/1",
  "values": [1, 2.5, "a\"b", null, true]
}"#;
        assert_eq!(s, want);
        let back: serde_json::Value = serde_json::from_str(&s).unwrap();
        assert_eq!(back, v);
    }

    #[test]
    fn top_level_values_and_arrays() {
        assert_eq!(layout(&json!(1.5)), "1.5");
        assert_eq!(layout(&json!([1, 2])), "[1, 2]");
        assert_eq!(layout(&json!([{"a": 1}, [2]])), "[\n  {\"a\": 1},\n  [2]\n]");
    }
}
