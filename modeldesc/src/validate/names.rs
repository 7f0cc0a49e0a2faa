//! The grammars the checks need: C identifiers, xs:dateTime and structured variable
//! names.

/// `[A-Za-z_][A-Za-z0-9_]*`
pub(super) fn is_c_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// xs:dateTime: `YYYY-MM-DDThh:mm:ss(.s+)?(Z|(+|-)hh:mm)?`, with field ranges checked
/// (not the day against the month's length).
pub(super) fn is_xs_date_time(s: &str) -> bool {
    let s = s.strip_prefix('-').unwrap_or(s);
    let Some((date, time)) = s.split_once('T') else {
        return false;
    };
    let d: Vec<&str> = date.split('-').collect();
    let digits = |x: &str, n: usize| x.len() == n && x.bytes().all(|b| b.is_ascii_digit());
    let in_range =
        |x: &str, lo: u32, hi: u32| x.parse::<u32>().is_ok_and(|v| (lo..=hi).contains(&v));
    if d.len() != 3
        || d[0].len() < 4
        || !d[0].bytes().all(|b| b.is_ascii_digit())
        || !digits(d[1], 2)
        || !in_range(d[1], 1, 12)
        || !digits(d[2], 2)
        || !in_range(d[2], 1, 31)
    {
        return false;
    }
    // Split off the time zone.
    let (clock, zone) = if let Some(c) = time.strip_suffix('Z') {
        (c, None)
    } else if let Some(p) = time.rfind(['+', '-']) {
        (&time[..p], Some(&time[p + 1..]))
    } else {
        (time, None)
    };
    if let Some(z) = zone {
        let Some((h, m)) = z.split_once(':') else {
            return false;
        };
        if !digits(h, 2) || !digits(m, 2) || !in_range(h, 0, 14) || !in_range(m, 0, 59) {
            return false;
        }
    }
    let (hms, frac) = match clock.split_once('.') {
        Some((a, f)) => (a, Some(f)),
        None => (clock, None),
    };
    if let Some(f) = frac {
        if f.is_empty() || !f.bytes().all(|b| b.is_ascii_digit()) {
            return false;
        }
    }
    let t: Vec<&str> = hms.split(':').collect();
    t.len() == 3
        && t.iter().all(|x| digits(x, 2))
        && in_range(t[0], 0, 24)
        && in_range(t[1], 0, 59)
        && in_range(t[2], 0, 59)
}

/// The EBNF of FMI 2.0 section 2.2.9 for variableNamingConvention="structured", as FMPy
/// encodes it:
///
/// ```text
/// name         = identifier | "der(" identifier ["," unsignedInteger] ")"
/// identifier   = B-name [arrayIndices] {"." B-name [arrayIndices]}
/// B-name       = nondigit {digit | nondigit} | Q-name
/// Q-name       = "'" (Q-char | escape) {Q-char | escape} "'"
/// arrayIndices = "[" unsignedInteger {"," unsignedInteger} "]"
/// ```
pub(super) fn is_structured_name(name: &str) -> bool {
    let b = name.as_bytes();
    if let Some(inner) = name.strip_prefix("der(").and_then(|r| r.strip_suffix(')')) {
        let ib = inner.as_bytes();
        let mut p = 0;
        if identifier(ib, &mut p) {
            if p == ib.len() {
                return true;
            }
            if ib[p] == b',' {
                p += 1;
                if unsigned(ib, &mut p) && p == ib.len() {
                    return true;
                }
            }
        }
    }
    let mut p = 0;
    identifier(b, &mut p) && p == b.len()
}

fn identifier(b: &[u8], p: &mut usize) -> bool {
    loop {
        if !b_name(b, p) {
            return false;
        }
        if b.get(*p) == Some(&b'[') && !array_indices(b, p) {
            return false;
        }
        if b.get(*p) == Some(&b'.') {
            *p += 1;
        } else {
            return true;
        }
    }
}

fn b_name(b: &[u8], p: &mut usize) -> bool {
    let nondigit = |c: u8| c == b'_' || c.is_ascii_alphabetic();
    match b.get(*p) {
        Some(&c) if nondigit(c) => {
            *p += 1;
            while b
                .get(*p)
                .is_some_and(|&c| nondigit(c) || c.is_ascii_digit())
            {
                *p += 1;
            }
            true
        }
        Some(b'\'') => {
            let start = *p;
            *p += 1;
            let mut count = 0;
            loop {
                match b.get(*p) {
                    Some(b'\'') if count > 0 => {
                        *p += 1;
                        return true;
                    }
                    Some(b'\\') => match b.get(*p + 1) {
                        Some(
                            b'\'' | b'"' | b'?' | b'\\' | b'a' | b'b' | b'f' | b'n' | b'r' | b't'
                            | b'v',
                        ) => {
                            *p += 2;
                            count += 1;
                        }
                        _ => break,
                    },
                    Some(&c)
                        if c.is_ascii_alphanumeric()
                            || b"_!#$%&()*+,-./:;<>=?@[]^{}|~ ".contains(&c) =>
                    {
                        *p += 1;
                        count += 1;
                    }
                    _ => break,
                }
            }
            *p = start;
            false
        }
        _ => false,
    }
}

fn array_indices(b: &[u8], p: &mut usize) -> bool {
    *p += 1; // '['
    loop {
        if !unsigned(b, p) {
            return false;
        }
        match b.get(*p) {
            Some(b',') => *p += 1,
            Some(b']') => {
                *p += 1;
                return true;
            }
            _ => return false,
        }
    }
}

fn unsigned(b: &[u8], p: &mut usize) -> bool {
    let start = *p;
    while b.get(*p).is_some_and(u8::is_ascii_digit) {
        *p += 1;
    }
    *p > start
}
