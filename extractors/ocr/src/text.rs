//! Read text → OSM tags.
//!
//! Each recognised line whose score reaches the threshold becomes at most one annotation:
//! 1. **Normalise**: collapse white space, strip punctuation at both ends, and write an
//!    all-capitals line (signs often are) in title case — "MAIN STREET" → "Main Street" —
//!    because OSM names are written that way.
//! 2. A **number-like** line — `12`, `12A`, `12 a`, `665-667`, `3/5` (1–4 digits, an optional
//!    letter, an optional range or fraction of the same) — is `addr:housenumber`.
//! 3. Otherwise the **lexicon** (a small multilingual list of category words, [`Lexicon`])
//!    is looked up word by word, longest phrase first, case- and accent-insensitively; the
//!    first hit gives the primary tag (`Kahvila` → `amenity=cafe`).
//! 4. A line with at least `min_name_chars` letters that is *not only* lexicon words is the
//!    `name`; a line made only of lexicon words ("PHARMACY") gives the category alone.
//!
//! Nothing else is guessed: no spelling correction, no joining of lines.

use std::collections::BTreeMap;

/// The shipped lexicon (`extractors/ocr/lexicon.json`).
pub const DEFAULT_LEXICON: &str = include_str!("../lexicon.json");

/// Errors of a lexicon file.
#[derive(Debug, thiserror::Error)]
#[error("{source_name}: {message}")]
pub struct LexiconError {
    /// The file (or `the shipped lexicon`).
    pub source_name: String,
    /// What is wrong.
    pub message: String,
}

/// Category words → one `key=value` tag each.
///
/// File format (JSON object): `{"amenity=cafe": ["cafe", "café", "kahvila", …], …}` — each key
/// a `key=value` tag, each value a list of words or phrases (matched case- and
/// accent-insensitively, as whole words).
#[derive(Clone, Debug, PartialEq)]
pub struct Lexicon {
    /// (folded words of the phrase, key, value), longest phrase first.
    entries: Vec<(Vec<String>, String, String)>,
}

impl Lexicon {
    /// Parses a lexicon file's text; `source_name` names it in errors.
    pub fn parse(text: &str, source_name: &str) -> Result<Lexicon, LexiconError> {
        let err = |message: String| LexiconError {
            source_name: source_name.to_owned(),
            message,
        };
        let m: BTreeMap<String, Vec<String>> = serde_json::from_str(text).map_err(|e| {
            err(format!(
                "not a lexicon (a JSON object of \"key=value\": [words]): {e}"
            ))
        })?;
        let mut entries = Vec::new();
        for (tag, words) in m {
            let Some((k, v)) = tag.split_once('=') else {
                return Err(err(format!("`{tag}` is not a key=value tag")));
            };
            if k.trim().is_empty() || v.trim().is_empty() {
                return Err(err(format!("`{tag}` has an empty key or value")));
            }
            for w in words {
                let folded = words_of(&w);
                if folded.is_empty() {
                    return Err(err(format!("`{tag}`: the entry {w:?} has no word")));
                }
                entries.push((folded, k.trim().to_owned(), v.trim().to_owned()));
            }
        }
        entries.sort_by(|a, b| b.0.len().cmp(&a.0.len()).then(a.0.cmp(&b.0)));
        Ok(Lexicon { entries })
    }

    /// The shipped lexicon.
    pub fn shipped() -> Result<Lexicon, LexiconError> {
        Lexicon::parse(
            DEFAULT_LEXICON,
            "the shipped lexicon (extractors/ocr/lexicon.json)",
        )
    }

    /// Entries (phrases).
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether there are no entries.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The first category in `words` (in reading order; at each position the longest
    /// phrase) and how many of the words lexicon phrases cover. A one-word entry of at least
    /// [`FUZZY_MIN_CHARS`] letters also matches a word one edit away (a misread letter).
    fn scan(&self, words: &[String]) -> (Option<(&str, &str)>, usize) {
        let (mut first, mut covered, mut i) = (None, 0, 0);
        while i < words.len() {
            let exact = self.entries.iter().find(|(p, _, _)| {
                p.len() <= words.len() - i && p.iter().zip(&words[i..]).all(|(a, b)| a == b)
            });
            let hit = exact.or_else(|| {
                self.entries.iter().find(|(p, _, _)| {
                    p.len() == 1
                        && p[0].chars().count() >= FUZZY_MIN_CHARS
                        && within_one_edit(&p[0], &words[i])
                })
            });
            match hit {
                Some((p, k, v)) => {
                    first.get_or_insert((k.as_str(), v.as_str()));
                    covered += p.len();
                    i += p.len();
                }
                None => i += 1,
            }
        }
        (first, covered)
    }
}

/// Least letters of a lexicon word matched with one misread letter.
pub const FUZZY_MIN_CHARS: usize = 6;

/// Whether `a` and `b` are at most one insertion, deletion or substitution apart.
fn within_one_edit(a: &str, b: &str) -> bool {
    let (a, b): (Vec<char>, Vec<char>) = (a.chars().collect(), b.chars().collect());
    let (short, long) = if a.len() <= b.len() {
        (&a, &b)
    } else {
        (&b, &a)
    };
    if long.len() - short.len() > 1 {
        return false;
    }
    let prefix = short
        .iter()
        .zip(long.iter())
        .take_while(|(x, y)| x == y)
        .count();
    if short.len() == long.len() {
        short[prefix..]
            .iter()
            .skip(1)
            .eq(long[prefix..].iter().skip(1))
    } else {
        short[prefix..].iter().eq(long[prefix + 1..].iter())
    }
}

/// Lower case with the accents of Latin letters removed (`Café` → `cafe`, `Straße` →
/// `strasse`, `Bäckerei` → `backerei`), for matching only.
pub fn fold(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars().flat_map(char::to_lowercase) {
        let r = match c {
            'à' | 'á' | 'â' | 'ã' | 'ä' | 'å' | 'ā' | 'ă' | 'ą' => "a",
            'æ' => "ae",
            'ç' | 'ć' | 'č' => "c",
            'ď' | 'đ' => "d",
            'è' | 'é' | 'ê' | 'ë' | 'ē' | 'ė' | 'ę' | 'ě' => "e",
            'ì' | 'í' | 'î' | 'ï' | 'ī' | 'į' => "i",
            'ł' | 'ľ' | 'ĺ' => "l",
            'ñ' | 'ń' | 'ň' => "n",
            'ò' | 'ó' | 'ô' | 'õ' | 'ö' | 'ø' | 'ō' | 'ő' => "o",
            'œ' => "oe",
            'ř' | 'ŕ' => "r",
            'ß' => "ss",
            'ś' | 'š' | 'ş' => "s",
            'ť' | 'ţ' => "t",
            'ù' | 'ú' | 'û' | 'ü' | 'ū' | 'ů' | 'ű' | 'ų' => "u",
            'ý' | 'ÿ' => "y",
            'ź' | 'ż' | 'ž' => "z",
            _ => {
                out.push(c);
                continue;
            }
        };
        out.push_str(r);
    }
    out
}

/// The folded words of `s` (split at anything that is not a letter or digit).
fn words_of(s: &str) -> Vec<String> {
    fold(s)
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(str::to_owned)
        .collect()
}

/// Collapses white space, strips punctuation at both ends, and title-cases an all-capitals
/// line (at least two letters, none lower case).
pub fn normalise(raw: &str) -> String {
    let collapsed = raw.split_whitespace().collect::<Vec<_>>().join(" ");
    let trimmed = collapsed.trim_matches(|c: char| {
        c.is_whitespace() || (!c.is_alphanumeric() && !matches!(c, '&' | '+' | '#' | '%'))
    });
    let letters = trimmed.chars().filter(|c| c.is_alphabetic()).count();
    let all_caps = letters >= 2 && !trimmed.chars().any(char::is_lowercase);
    if !all_caps {
        return trimmed.to_owned();
    }
    let mut out = String::with_capacity(trimmed.len());
    let mut word_start = true;
    for c in trimmed.chars() {
        if c.is_alphabetic() {
            if word_start {
                out.push(c);
            } else {
                out.extend(c.to_lowercase());
            }
            word_start = false;
        } else {
            out.push(c);
            word_start = !c.is_alphanumeric() && c != '\'';
        }
    }
    out
}

/// The house number a line is, when it is one (see the module docs), in OSM's spelling:
/// no inner spaces, an en dash as `-`.
pub fn house_number(line: &str) -> Option<String> {
    fn part(s: &str) -> Option<String> {
        let s = s.trim();
        let digits = s.chars().take_while(char::is_ascii_digit).count();
        if !(1..=4).contains(&digits) || s.starts_with('0') {
            return None;
        }
        let rest = s[digits..].trim_start();
        let mut letters = rest.chars();
        match (letters.next(), letters.next()) {
            (None, _) => Some(s[..digits].to_owned()),
            (Some(c), None) if c.is_ascii_alphabetic() => Some(format!("{}{c}", &s[..digits])),
            _ => None,
        }
    }
    let line = line.trim();
    let line = line.replace(['–', '—'], "-");
    for sep in ['-', '/'] {
        if let Some((a, b)) = line.split_once(sep) {
            return Some(format!("{}{sep}{}", part(a)?, part(b)?));
        }
    }
    part(&line)
}

/// Text settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TextOptions {
    /// Least letters of a name.
    pub min_name_chars: usize,
}

/// The tags one line of read text gives (empty: nothing usable).
pub fn tags_of(raw: &str, lexicon: &Lexicon, o: &TextOptions) -> BTreeMap<String, String> {
    let mut tags = BTreeMap::new();
    let text = normalise(raw);
    if text.is_empty() {
        return tags;
    }
    if let Some(n) = house_number(&text) {
        tags.insert("addr:housenumber".to_owned(), n);
        return tags;
    }
    let words = words_of(&text);
    let (category, covered) = lexicon.scan(&words);
    if let Some((k, v)) = category {
        tags.insert(k.to_owned(), v.to_owned());
    }
    let letters = text.chars().filter(|c| c.is_alphabetic()).count();
    if covered < words.len() && letters >= o.min_name_chars {
        tags.insert("name".to_owned(), text);
    }
    tags
}

#[cfg(test)]
mod tests {
    use super::*;

    const O: TextOptions = TextOptions { min_name_chars: 3 };

    fn lex() -> Lexicon {
        Lexicon::shipped().unwrap_or_else(|e| panic!("{e}"))
    }

    fn tags(raw: &str) -> Vec<(String, String)> {
        tags_of(raw, &lex(), &O).into_iter().collect()
    }

    fn kv(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
        pairs
            .iter()
            .map(|(k, v)| ((*k).to_owned(), (*v).to_owned()))
            .collect()
    }

    #[test]
    fn normalisation() {
        assert_eq!(normalise("  MAIN   STREET. "), "Main Street");
        assert_eq!(normalise("«Kahvila Sävy»"), "Kahvila Sävy");
        assert_eq!(normalise("McDONALD'S"), "McDONALD'S");
        assert_eq!(normalise("O'BRIEN'S PUB"), "O'brien's Pub");
        assert_eq!(normalise("24h"), "24h");
        assert_eq!(normalise("...!"), "");
        assert_eq!(fold("Straße Café BÄCKEREI"), "strasse cafe backerei");
    }

    #[test]
    fn house_numbers() {
        for (s, n) in [
            ("12", "12"),
            ("12A", "12A"),
            ("12 a", "12a"),
            ("665-667", "665-667"),
            ("665 – 667", "665-667"),
            ("3/5", "3/5"),
        ] {
            assert_eq!(house_number(s).as_deref(), Some(n), "{s}");
        }
        for s in [
            "12345", "0", "07", "12AB", "A12", "24h7", "", "1-", "Main 12",
        ] {
            assert_eq!(house_number(s), None, "{s}");
        }
    }

    #[test]
    fn lines_become_tags() {
        assert_eq!(tags("MAIN STREET"), kv(&[("name", "Main Street")]));
        assert_eq!(
            tags("Kahvila Sävy"),
            kv(&[("amenity", "cafe"), ("name", "Kahvila Sävy")])
        );
        assert_eq!(tags("PHARMACY"), kv(&[("amenity", "pharmacy")]));
        assert_eq!(tags("Apotek"), kv(&[("amenity", "pharmacy")]));
        assert_eq!(tags("farmacia"), kv(&[("amenity", "pharmacy")]));
        assert_eq!(
            tags("HOTEL ASTORIA"),
            kv(&[("name", "Hotel Astoria"), ("tourism", "hotel")])
        );
        assert_eq!(tags("12A"), kv(&[("addr:housenumber", "12A")]));
        assert_eq!(tags("ab"), kv(&[]));
        assert_eq!(tags("- -"), kv(&[]));
        // One misread letter in a long lexicon word still finds it; short words must be exact.
        assert_eq!(
            tags("Backerel Schmidt"),
            kv(&[("name", "Backerel Schmidt"), ("shop", "bakery")])
        );
        assert_eq!(tags("Kahvlla"), kv(&[("amenity", "cafe")]));
        assert_eq!(tags("Hotell"), kv(&[("tourism", "hotel")])); // hotelli, one letter off
        assert_eq!(tags("Bark"), kv(&[("name", "Bark")])); // bar: too short to be fuzzy
        assert!(within_one_edit("kahvila", "kahvla") && within_one_edit("abc", "abcd"));
        assert!(!within_one_edit("kahvila", "kahvlla_") && !within_one_edit("ab", "ba"));
        // Longest phrase first: a police station is not a railway station.
        assert_eq!(tags("Police Station"), kv(&[("amenity", "police")]));
    }

    #[test]
    fn lexicon_files_are_checked() {
        let l = lex();
        assert!(l.len() > 100, "{}", l.len());
        let e = Lexicon::parse("{\"amenity\": [\"x\"]}", "lex.json")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("lex.json") && e.contains("key=value"), "{e}");
        assert!(Lexicon::parse("[1]", "lex.json").is_err());
        assert!(Lexicon::parse("{\"a=b\": [\" \"]}", "lex.json").is_err());
    }
}
