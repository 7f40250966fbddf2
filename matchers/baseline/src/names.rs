//! Name normalisation and similarity.

/// Folds common Latin diacritics to ASCII (`ä` → `a`, `ß` → `ss`, …); other characters are
/// kept.
pub fn fold_diacritics(c: char, out: &mut String) {
    let s = match c {
        'à' | 'á' | 'â' | 'ã' | 'ä' | 'å' | 'ā' | 'ą' => "a",
        'æ' => "ae",
        'ç' | 'č' | 'ć' => "c",
        'ď' => "d",
        'è' | 'é' | 'ê' | 'ë' | 'ē' | 'ę' | 'ě' => "e",
        'ì' | 'í' | 'î' | 'ï' | 'ī' => "i",
        'ł' => "l",
        'ñ' | 'ń' | 'ň' => "n",
        'ò' | 'ó' | 'ô' | 'õ' | 'ö' | 'ø' | 'ō' | 'ő' => "o",
        'œ' => "oe",
        'ř' => "r",
        'š' | 'ś' | 'ş' => "s",
        'ß' => "ss",
        'ť' => "t",
        'ù' | 'ú' | 'û' | 'ü' | 'ū' | 'ů' | 'ű' => "u",
        'ý' | 'ÿ' => "y",
        'ž' | 'ź' | 'ż' => "z",
        _ => {
            out.push(c);
            return;
        }
    };
    out.push_str(s);
}

/// Long and short forms that name the same word; both map to the short form.
const ABBREVIATIONS: [(&str, &str); 16] = [
    ("street", "st"),
    ("saint", "st"),
    ("avenue", "ave"),
    ("road", "rd"),
    ("boulevard", "blvd"),
    ("drive", "dr"),
    ("doctor", "dr"),
    ("square", "sq"),
    ("place", "pl"),
    ("lane", "ln"),
    ("mount", "mt"),
    ("centre", "ctr"),
    ("center", "ctr"),
    ("north", "n"),
    ("south", "s"),
    ("and", "&"),
];

/// A canonical form of a name: lower case, diacritics folded, punctuation removed,
/// abbreviations unified, words sorted (so word order does not matter).
pub fn normalize(name: &str) -> String {
    let mut folded = String::with_capacity(name.len());
    for c in name.chars().flat_map(char::to_lowercase) {
        fold_diacritics(c, &mut folded);
    }
    let mut words: Vec<&str> = folded
        .split(|c: char| !(c.is_alphanumeric() || c == '&'))
        .filter(|w| !w.is_empty())
        .map(|w| {
            ABBREVIATIONS
                .iter()
                .find(|(long, short)| w == *long || w == *short)
                .map_or(w, |(_, short)| short)
        })
        .collect();
    words.sort_unstable();
    words.join(" ")
}

/// Levenshtein distance over characters.
pub fn levenshtein(a: &[char], b: &[char]) -> usize {
    if a.is_empty() {
        return b.len();
    }
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur = vec![0; b.len() + 1];
    for (i, &ca) in a.iter().enumerate() {
        cur[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

/// Similarity in [0, 1] of two normalised names: 1 when equal, 0.9 when one contains the
/// other (at least 4 characters; the paper does not count substrings as different
/// landmarks), else 1 − Levenshtein / longer length.
pub fn similarity(a: &str, b: &str) -> f32 {
    if a == b {
        return 1.0;
    }
    if a.is_empty() || b.is_empty() {
        return 0.0;
    }
    let (short, long) = if a.len() <= b.len() { (a, b) } else { (b, a) };
    if short.len() >= 4 && long.contains(short) {
        return 0.9;
    }
    let ac: Vec<char> = a.chars().collect();
    let bc: Vec<char> = b.chars().collect();
    let longest = ac.len().max(bc.len());
    // Cheap bound: the distance is at least the length difference.
    if (ac.len().abs_diff(bc.len()) as f32) / longest as f32 > 0.5 {
        return 1.0 - ac.len().abs_diff(bc.len()) as f32 / longest as f32;
    }
    1.0 - levenshtein(&ac, &bc) as f32 / longest as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation_absorbs_case_order_diacritics_and_abbreviations() {
        assert_eq!(normalize("West 18th Street"), normalize("18th st. WEST"));
        assert_eq!(normalize("Saint Louis Avenue"), normalize("St. Louis Ave"));
        assert_eq!(normalize("Kahvila Sävy"), normalize("kahvila savy"));
        assert_eq!(
            normalize("Don Pedro Carnitas"),
            normalize("Carnitas Don Pedro")
        );
        assert_ne!(normalize("McDonald's"), normalize("Wendy's"));
    }

    #[test]
    fn similarity_rewards_typos_and_substrings_not_different_names() {
        let s = |a: &str, b: &str| similarity(&normalize(a), &normalize(b));
        assert_eq!(s("Stockmann", "STOCKMANN"), 1.0);
        assert!(s("Stockmann", "Stockman") > 0.85);
        assert_eq!(s("Kamppi", "Kauppakeskus Kamppi"), 0.9);
        assert!(s("McDonald's", "Wendy's") < 0.5);
        assert!(s("Mannerheimintie", "Mechelininkatu") < 0.6);
        assert_eq!(levenshtein(&['a', 'b'], &['b']), 1);
    }
}
