//! The ways VLM extractions differ from the map: name noise and minor tag mistakes.

use rand::Rng;
use rand::seq::IndexedRandom;

/// Abbreviations a sign or a VLM may use for a long word.
const ABBREVIATE: [(&str, &str); 8] = [
    ("Street", "St"),
    ("Saint", "St."),
    ("Avenue", "Ave"),
    ("Road", "Rd"),
    ("Boulevard", "Blvd"),
    ("Square", "Sq"),
    ("katu", "k."),
    ("tie", "t."),
];

fn strip_diacritics(s: &str) -> String {
    s.chars()
        .map(|c| match c {
            'ä' | 'å' | 'á' | 'à' | 'â' => 'a',
            'Ä' | 'Å' | 'Á' | 'À' | 'Â' => 'A',
            'ö' | 'ó' | 'ò' | 'ô' | 'ø' => 'o',
            'Ö' | 'Ó' | 'Ò' | 'Ô' | 'Ø' => 'O',
            'é' | 'è' | 'ê' | 'ë' => 'e',
            'É' | 'È' | 'Ê' | 'Ë' => 'E',
            'ü' | 'ú' | 'ù' | 'û' => 'u',
            'Ü' | 'Ú' | 'Ù' | 'Û' => 'U',
            'í' | 'ì' | 'î' | 'ï' => 'i',
            'ñ' => 'n',
            'ç' => 'c',
            _ => c,
        })
        .collect()
}

fn typo(s: &str, rng: &mut impl Rng) -> String {
    let mut cs: Vec<char> = s.chars().collect();
    if cs.len() < 3 {
        return s.to_owned();
    }
    // Never touch the first character: signs and VLMs rarely get the initial wrong.
    let i = rng.random_range(1..cs.len());
    match rng.random_range(0..4) {
        0 => {
            cs.remove(i);
        }
        1 => cs.insert(i, cs[i - 1]),
        2 if i + 1 < cs.len() => cs.swap(i, i + 1),
        _ => {
            let alphabet = "aeiounrstlkm";
            let k = rng.random_range(0..alphabet.len());
            cs[i] = alphabet.as_bytes()[k] as char;
        }
    }
    cs.into_iter().collect()
}

/// One kind of name noise, chosen uniformly: word order, an abbreviation, letter case,
/// missing diacritics, or a one-character typo. A kind that does not apply (no second word,
/// nothing to abbreviate, no diacritics) falls back to a typo.
pub fn noisy_name(name: &str, rng: &mut impl Rng) -> String {
    match rng.random_range(0..5) {
        0 => {
            let mut words: Vec<&str> = name.split_whitespace().collect();
            if words.len() >= 2 {
                words.rotate_left(1);
                return words.join(" ");
            }
        }
        1 => {
            for (long, short) in ABBREVIATE {
                if name.contains(long) {
                    return name.replacen(long, short, 1);
                }
            }
        }
        2 => {
            return if rng.random::<bool>() {
                name.to_uppercase()
            } else {
                name.to_lowercase()
            };
        }
        3 => {
            let s = strip_diacritics(name);
            if s != name {
                return s;
            }
        }
        _ => {}
    }
    typo(name, rng)
}

/// Category values a VLM confuses with each other (the paper's Carnitas Don Pedro is a
/// `restaurant` in the panorama and a `cafe` in OSM).
pub(crate) const CONFUSABLE: [(&str, &[&str]); 6] = [
    (
        "amenity",
        &["cafe", "restaurant", "fast_food", "bar", "pub"],
    ),
    ("amenity", &["bank", "atm"]),
    ("amenity", &["pharmacy", "doctors", "clinic"]),
    ("shop", &["convenience", "supermarket", "kiosk"]),
    ("shop", &["clothes", "boutique", "fashion"]),
    ("tourism", &["hotel", "hostel", "guest_house"]),
];

/// Building values of different specificity.
const BUILDING_VALUES: [&str; 6] = [
    "yes",
    "apartments",
    "residential",
    "commercial",
    "retail",
    "office",
];

/// Applies one minor tag mistake (a mistake unlikely to change which landmark it is) to
/// `tags`, chosen uniformly among those that apply: `building:levels` off by one, a
/// house-number typo, a more or less specific `building` value, or a related category swap.
/// When none applies, a generic `building=yes` is added. Returns what was done.
pub fn minor_mistake(tags: &mut Vec<(String, String)>, rng: &mut impl Rng) -> &'static str {
    let find = |tags: &Vec<(String, String)>, k: &str| tags.iter().position(|(key, _)| key == k);
    let mut options: Vec<u8> = Vec::new();
    if let Some(i) = find(tags, "building:levels")
        && tags[i].1.parse::<u32>().is_ok()
    {
        options.push(0);
    }
    if find(tags, "addr:housenumber").is_some() {
        options.push(1);
    }
    if find(tags, "building").is_some() {
        options.push(2);
    }
    if tags.iter().any(|(k, v)| {
        CONFUSABLE
            .iter()
            .any(|(ck, g)| ck == k && g.contains(&v.as_str()))
    }) {
        options.push(3);
    }
    let Some(&choice) = options.choose(rng) else {
        tags.push(("building".into(), "yes".into()));
        return "added building=yes";
    };
    match choice {
        0 => {
            if let Some(i) = find(tags, "building:levels") {
                let n: u32 = tags[i].1.parse().unwrap_or(1);
                let m = if n <= 1 || rng.random::<bool>() {
                    n + 1
                } else {
                    n - 1
                };
                tags[i].1 = m.to_string();
            }
            "building:levels off by one"
        }
        1 => {
            if let Some(i) = find(tags, "addr:housenumber") {
                let v = &tags[i].1;
                tags[i].1 = match v.parse::<u64>() {
                    Ok(n) if rng.random::<bool>() => (n + 1).to_string(),
                    Ok(n) => format!("{n}A"),
                    Err(_) => v.trim_end_matches(|c: char| !c.is_ascii_digit()).to_owned(),
                };
            }
            "house-number typo"
        }
        2 => {
            if let Some(i) = find(tags, "building") {
                let cur = tags[i].1.clone();
                let others: Vec<&&str> = BUILDING_VALUES.iter().filter(|v| **v != cur).collect();
                let pick = if cur == "yes" {
                    others.choose(rng).map_or("apartments", |v| **v)
                } else {
                    "yes"
                };
                tags[i].1 = pick.to_owned();
            }
            "building specificity"
        }
        _ => {
            for (k, v) in tags.iter_mut() {
                if let Some((_, group)) = CONFUSABLE
                    .iter()
                    .find(|(ck, g)| ck == k && g.contains(&v.as_str()))
                {
                    let others: Vec<&&str> = group.iter().filter(|g| **g != v.as_str()).collect();
                    if let Some(o) = others.choose(rng) {
                        *v = (**o).to_owned();
                    }
                    break;
                }
            }
            "related category swap"
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn name_noise_changes_the_surface_not_the_identity() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut changed = 0;
        for _ in 0..200 {
            let n = noisy_name("Kauppakeskus Kamppi", &mut rng);
            changed += usize::from(n != "Kauppakeskus Kamppi");
            assert!(n.to_lowercase().contains("kamppi") || n.len() >= 17, "{n}");
        }
        assert!(changed > 150);
        assert_eq!(strip_diacritics("Sävy Öljy"), "Savy Oljy");
    }

    #[test]
    fn minor_mistakes_apply_where_they_can() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut tags = vec![
            ("building".to_string(), "yes".to_string()),
            ("building:levels".into(), "5".into()),
        ];
        for _ in 0..20 {
            let mut t = tags.clone();
            let what = minor_mistake(&mut t, &mut rng);
            assert_ne!(t, tags, "{what}");
        }
        tags = vec![("amenity".into(), "cafe".into())];
        let what = minor_mistake(&mut tags, &mut rng);
        assert_eq!(what, "related category swap");
        assert_ne!(tags[0].1, "cafe");
        let mut none = vec![("name".to_string(), "X".to_string())];
        assert_eq!(minor_mistake(&mut none, &mut rng), "added building=yes");
    }
}
