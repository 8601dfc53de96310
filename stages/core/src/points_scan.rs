//! A strict reader for the elements of a `dhcal.observations/1` `points` array in the plain
//! shape every dhcal stage and converter writes, straight into [`Columns`]: objects of `id` (a
//! string without escapes), `joints_rad` (numbers), `position_m` (three numbers) and optionally
//! `sigma_m` (a number or null), in any order; a point in the exact layout dhcal's writers use
//! is matched against its fixed bytes first. It checks each number against JSON's grammar
//! itself (where fast-float2's is wider) and reads its value with fast-float2 (correctly
//! rounded, like serde_json's exact `float_roundtrip` path, and several times faster), so the
//! values are the same bit for bit (tested). Anything else (an escape, another field, a
//! duplicate key, a number out of range, bad syntax) returns `None` and the caller decodes with
//! serde_json, whose answer and error messages are then the only ones anyone sees: this is an
//! accelerator, never a second grammar.

use crate::point_table::Columns;

struct Cursor<'a> {
    b: &'a [u8],
    i: usize,
    scratch: Vec<f64>,
}

impl<'a> Cursor<'a> {
    #[inline]
    fn ws(&mut self) {
        while let Some(b' ' | b'\n' | b'\r' | b'\t') = self.b.get(self.i) {
            self.i += 1;
        }
    }

    /// The next non-blank byte, not consumed.
    #[inline]
    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.b.get(self.i).copied()
    }

    #[inline]
    fn eat(&mut self, c: u8) -> Option<()> {
        (self.peek()? == c).then(|| self.i += 1)
    }

    /// The bytes of a string without escapes or control characters.
    fn raw_string(&mut self) -> Option<&'a [u8]> {
        self.eat(b'"')?;
        let start = self.i;
        loop {
            match *self.b.get(self.i)? {
                b'"' => break,
                b'\\' | 0..=0x1f => return None,
                _ => self.i += 1,
            }
        }
        self.i += 1;
        Some(&self.b[start..self.i - 1])
    }

    /// A string without escapes or control characters, valid UTF-8.
    fn string(&mut self) -> Option<&'a str> {
        std::str::from_utf8(self.raw_string()?).ok()
    }

    /// A number in JSON's grammar (`-? (0 | [1-9][0-9]*) (. [0-9]+)? ([eE] [+-]? [0-9]+)?`),
    /// finite as an f64.
    fn number(&mut self) -> Option<f64> {
        self.ws();
        let b = self.b;
        let start = self.i;
        // JSON's grammar is checked here where fast-float2's is wider (a sign other than one
        // minus, leading zeros, `inf`/`nan`, a decimal point without a digit after it); the
        // rest, fraction digits and an exponent with digits, the two share, and fast-float2
        // stops where JSON's number ends, so one pass over the digits reads the value.
        let mut i = start + usize::from(b.get(start) == Some(&b'-'));
        match b.get(i)? {
            b'0' => {
                if b.get(i + 1).is_some_and(u8::is_ascii_digit) {
                    return None;
                }
                i += 1;
            }
            b'1'..=b'9' => {
                i += 1;
                while b.get(i).is_some_and(u8::is_ascii_digit) {
                    i += 1;
                }
            }
            _ => return None,
        }
        if b.get(i) == Some(&b'.') && !b.get(i + 1).is_some_and(u8::is_ascii_digit) {
            return None;
        }
        let (v, len): (f64, usize) = fast_float2::parse_partial(&b[start..]).ok()?;
        // (It reads at least the integer part checked above.)
        if start + len < i {
            return None;
        }
        self.i = start + len;
        v.is_finite().then_some(v)
    }

    /// `[` numbers separated by `,` `]` into `out`.
    fn numbers(&mut self, out: &mut Vec<f64>) -> Option<()> {
        self.eat(b'[')?;
        if self.peek()? == b']' {
            self.i += 1;
            return Some(());
        }
        loop {
            out.push(self.number()?);
            match self.peek()? {
                b',' => self.i += 1,
                b']' => {
                    self.i += 1;
                    return Some(());
                }
                _ => return None,
            }
        }
    }

    /// `[x, y, z]`.
    fn triple(&mut self) -> Option<[f64; 3]> {
        self.eat(b'[')?;
        let x = self.number()?;
        self.eat(b',')?;
        let y = self.number()?;
        self.eat(b',')?;
        let z = self.number()?;
        self.eat(b']')?;
        Some([x, y, z])
    }

    /// `lit` next, byte for byte (no blanks skipped), consumed.
    #[inline]
    fn lit(&mut self, lit: &[u8]) -> Option<()> {
        (self.b.get(self.i..self.i + lit.len())? == lit).then(|| self.i += lit.len())
    }

    /// A `sigma_m` value: a number or `null`.
    fn sigma(&mut self) -> Option<Option<f64>> {
        if self.peek()? == b'n' {
            self.lit(b"null")?;
            return Some(None);
        }
        self.number().map(Some)
    }

    /// One point in the layout dhcal's writers use, `{"id": "…", "joints_rad": [a, b, …],
    /// "position_m": [x, y, z]}` (and `, "sigma_m": s` before the brace, as dhcal's extracted
    /// points carry) with exactly these blanks, read by comparing its fixed bytes;
    /// `None` with nothing consumed or appended when the point is laid out otherwise (or holds
    /// something [`Cursor::point`] would refuse: it then decides).
    fn plain_point(&mut self, out: &mut Columns) -> Option<()> {
        let at = self.i;
        let mut q = std::mem::take(&mut self.scratch);
        q.clear();
        let read = (|| {
            self.lit(b"{\"id\": ")?;
            let id = self.string()?;
            self.lit(b", \"joints_rad\": [")?;
            if self.b.get(self.i) != Some(&b']') {
                loop {
                    q.push(self.number()?);
                    if self.lit(b", ").is_none() {
                        break;
                    }
                }
            }
            self.lit(b"], \"position_m\": ")?;
            let position = self.triple()?;
            let sigma = match self.lit(b", \"sigma_m\": ") {
                Some(()) => self.sigma()?,
                None => None,
            };
            self.lit(b"}")?;
            out.push(id, &q, position, sigma)
        })();
        self.scratch = q;
        if read.is_none() {
            self.i = at;
        }
        read
    }

    /// One point object, appended to `out` (see [`Columns::push`] for what it refuses).
    fn point(&mut self, out: &mut Columns) -> Option<()> {
        self.eat(b'{')?;
        let mut id = None;
        let mut q = std::mem::take(&mut self.scratch);
        q.clear();
        let mut joints = false;
        let mut position = None;
        let mut sigma: Option<Option<f64>> = None;
        if self.peek()? != b'}' {
            loop {
                let key = self.raw_string()?;
                self.eat(b':')?;
                match key {
                    b"id" if id.is_none() => id = Some(self.string()?),
                    b"joints_rad" if !joints => {
                        self.numbers(&mut q)?;
                        joints = true;
                    }
                    b"position_m" if position.is_none() => position = Some(self.triple()?),
                    b"sigma_m" if sigma.is_none() => sigma = Some(self.sigma()?),
                    _ => return None,
                }
                match self.peek()? {
                    b',' => self.i += 1,
                    b'}' => break,
                    _ => return None,
                }
            }
        }
        self.i += 1;
        if !joints {
            return None;
        }
        let pushed = out.push(id?, &q, position?, sigma.flatten());
        self.scratch = q;
        pushed
    }
}

/// The points of one piece of a `points` array: `bytes[from]` is the array's `[` or the `,`
/// before the piece's first element; the piece ends at the `,` at offset `to`, or with `to` of
/// `None` at the array's `]`, and then the offset just past that `]` is returned too (0
/// otherwise). `None` if the piece is not exactly a run of plain points (see the module text)
/// with `dof` joint values each.
pub fn scan_points(bytes: &[u8], from: usize, to: Option<usize>, dof: usize) -> Option<(Columns, usize)> {
    let mut c = Cursor {
        b: bytes,
        i: from,
        scratch: Vec::new(),
    };
    let first = *bytes.get(from)?;
    if first != b'[' && first != b',' {
        return None;
    }
    c.i += 1;
    let mut points = Columns::new(
        dof,
        match to {
            Some(t) => t.saturating_sub(from) / 96 + 1,
            None => (bytes.len() - from) / 96 + 1,
        },
    );
    if first == b'[' && to.is_none() && c.peek()? == b']' {
        return Some((points, c.i + 1));
    }
    loop {
        c.ws();
        if c.plain_point(&mut points).is_none() {
            c.point(&mut points)?;
        }
        let at = {
            c.ws();
            c.i
        };
        match (bytes.get(at)?, to) {
            (b',', Some(t)) if at == t => return Some((points, 0)),
            (b',', _) if to.is_none_or(|t| at < t) => c.i += 1,
            (b']', None) => return Some((points, at + 1)),
            _ => return None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn serde_f64(s: &str) -> Option<f64> {
        serde_json::from_str::<f64>(s).ok()
    }

    fn scan_f64(s: &str) -> Option<f64> {
        let mut c = Cursor {
            b: s.as_bytes(),
            i: 0,
            scratch: Vec::new(),
        };
        let v = c.number()?;
        (c.i == s.len()).then_some(v)
    }

    #[test]
    fn numbers_read_exactly_as_serde_json_reads_them() {
        let cases = [
            "0",
            "-0",
            "-0.0",
            "1",
            "12345678901234567890",
            "123456789012345678901234567890",
            "-9223372036854775808",
            "9007199254740993",
            "0.1",
            "-0.30808787072245747",
            "0.46105350924320965",
            "2.2250738585072011e-308",
            "2.2250738585072014E-308",
            "5e-324",
            "4.9406564584124654e-324",
            "1e-400",
            "1.7976931348623157e308",
            "1e+2",
            "1E-2",
            "0.000000000000000000000000000000000000000001",
            "3.14159265358979323846264338327950288419716939937510582097494459",
        ];
        for s in cases {
            let a = serde_f64(s).unwrap_or_else(|| panic!("serde reads {s}"));
            let b = scan_f64(s).unwrap_or_else(|| panic!("scan reads {s}"));
            assert_eq!(a.to_bits(), b.to_bits(), "{s}");
        }
        // Random doubles in their shortest and in long forms.
        let mut x = 0x9e3779b97f4a7c15u64;
        for _ in 0..20000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let v = f64::from_bits(x);
            if !v.is_finite() {
                continue;
            }
            for s in [
                format!("{v:?}"),
                format!("{v:.20e}"),
                format!("{:.25}", v * 1e-300),
            ] {
                assert_eq!(
                    serde_f64(&s).map(f64::to_bits),
                    scan_f64(&s).map(f64::to_bits),
                    "{s}"
                );
            }
        }
    }

    #[test]
    fn anything_outside_json_number_grammar_or_range_is_refused() {
        for s in [
            "", "-", "+1", "01", "1.", ".5", "1e", "1e+", "inf", "NaN", "0x10", "1e400", "-1e400", "-01",
            "00", "0123", "1.e5", "-.5", "0.", "-0.e1", "1.5.5", "1E+", "1e-", "Infinity", "-inf", "nan",
            "-", "--1", "-+1", "1x", "1_000", "1,5",
        ] {
            assert_eq!(scan_f64(s), None, "{s:?}");
            assert_eq!(
                serde_f64(s),
                None,
                "serde reads {s:?} (then the scanner should too)"
            );
        }
    }

    fn scan_all(doc: &str, dof: usize) -> Option<crate::point_table::PointTable> {
        let (p, end) = scan_points(doc.as_bytes(), 0, None, dof)?;
        assert_eq!(end, doc.trim_end().len());
        Some(p.finish())
    }

    #[test]
    fn plain_points_in_any_key_order_and_nothing_else() {
        let p = scan_all(
            r#"[ {"id": "a", "joints_rad": [0.5, -1], "position_m": [1, 2, 3e-3]},
                {"position_m": [0,0,0],"sigma_m":null,"joints_rad":[2, 3],"id":"b"},
                {"sigma_m": 2.5e-4, "id": "c", "joints_rad": [1, 0], "position_m": [4, 5, 6]} ]"#,
            2,
        )
        .unwrap();
        assert_eq!(p.len(), 3);
        assert_eq!((p.id(0), p.joints_of(0)), ("a", &[0.5, -1.0][..]));
        assert_eq!((p.id(1), p.joints_of(1), p.id(2)), ("b", &[2.0, 3.0][..], "c"));
        assert_eq!(p.positions()[0], nalgebra::Vector3::new(1.0, 2.0, 3e-3));
        assert_eq!(p.sigma_m(), &[None, None, Some(2.5e-4)]);
        assert_eq!(scan_all("[]", 2).unwrap().len(), 0);
        // A point with another number of joint values, or a sigma a document cannot have.
        for bad in [
            r#"[{"id": "a", "joints_rad": [1, 2, 3], "position_m": [1, 2, 3]}]"#,
            r#"[{"id": "a", "joints_rad": [1, 2], "position_m": [1, 2, 3], "sigma_m": 0}]"#,
            r#"[{"id": "a", "joints_rad": [1, 2], "position_m": [1, 2, 3], "sigma_m": -1e-3}]"#,
        ] {
            assert!(scan_all(bad, 2).is_none(), "{bad}");
        }
        for bad in [
            r#"[{"id": "a\"b", "joints_rad": [], "position_m": [1, 2, 3]}]"#,
            r#"[{"id": "a", "joints_rad": [], "position_m": [1, 2, 3], "spread_m": 1}]"#,
            r#"[{"id": "a", "id": "b", "joints_rad": [], "position_m": [1, 2, 3]}]"#,
            r#"[{"id": "a", "joints_rad": [], "position_m": [1, 2]}]"#,
            r#"[{"id": "a", "position_m": [1, 2, 3]}]"#,
            r#"[{"id": "a", "joints_rad": [1,], "position_m": [1, 2, 3]}]"#,
            r#"[{"id": "a", "joints_rad": [1], "position_m": [1, 2, 3],}]"#,
            r#"[{"id": "a", "joints_rad": [1], "position_m": [1, 2, 3]},]"#,
            r#"[{"id": "a", "joints_rad": [1], "position_m": [1, 2, 3]}"#,
            r#"[{"id": 1, "joints_rad": [1], "position_m": [1, 2, 3]}]"#,
            r#"[{"id": "a", "joints_rad": [1], "position_m": [1, 2, 3], "sigma_m": nul}]"#,
        ] {
            assert!(scan_all(bad, 1).is_none(), "{bad}");
            // serde either refuses it or reads something the scanner leaves to it.
        }
    }

    #[test]
    fn a_piece_ends_exactly_at_its_cut() {
        let doc = br#"[{"id": "a", "joints_rad": [1], "position_m": [1, 2, 3]}, {"id": "b", "joints_rad": [2], "position_m": [1, 2, 3]}]"#;
        let cut = doc.iter().position(|&b| b == b'}').unwrap() + 1;
        let (a, end) = scan_points(doc, 0, Some(cut), 1).unwrap();
        assert_eq!((a.len(), end), (1, 0));
        let (b, end) = scan_points(doc, cut, None, 1).unwrap();
        assert_eq!((b.finish().id(0), end), ("b", doc.len()));
        // A cut that is not where the piece's elements end is refused.
        assert!(scan_points(doc, 0, Some(cut + 1), 1).is_none());
        assert!(scan_points(doc, 0, Some(doc.len() - 1), 1).is_none());
    }
}
