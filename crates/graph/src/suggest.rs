//! "Did you mean ...?": the closest valid word to a misspelt one.

/// The candidate closest to `word`, if one is close enough to be a likely typo: within
/// two edits (Levenshtein, case-insensitive), or a Jaro-Winkler similarity of at least
/// 0.85 (which catches shared prefixes such as `passthru` / `passthrough`).
pub fn closest<'c>(word: &str, candidates: &[&'c str]) -> Option<&'c str> {
    let word = word.to_lowercase();
    let mut best: Option<(&'c str, usize, f64)> = None;
    for &candidate in candidates {
        let lower = candidate.to_lowercase();
        let edits = strsim::levenshtein(&word, &lower);
        let similarity = strsim::jaro_winkler(&word, &lower);
        let close = edits <= 2.min(word.chars().count().saturating_sub(1))
            || (similarity >= 0.85 && edits < lower.chars().count());
        if !close {
            continue;
        }
        let better = match best {
            None => true,
            Some((_, best_edits, best_similarity)) => {
                edits < best_edits || (edits == best_edits && similarity > best_similarity)
            }
        };
        if better {
            best = Some((candidate, edits, similarity));
        }
    }
    best.map(|(candidate, _, _)| candidate)
}

/// `; did you mean `x`?` when a candidate is close, otherwise `; <list_intro> a, b, c`
/// (nothing when there are no candidates).
pub fn hint(word: &str, candidates: &[&str], list_intro: &str) -> String {
    match closest(word, candidates) {
        Some(candidate) => format!("; did you mean `{candidate}`?"),
        None if candidates.is_empty() => String::new(),
        None => format!("; {list_intro} {}", list(candidates)),
    }
}

/// `a`, `b`, `c`
pub fn list(words: &[&str]) -> String {
    words
        .iter()
        .map(|word| format!("`{word}`"))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    const KEYS: &[&str] = &["rate_hz", "rings", "columns", "frames", "range_noise_m"];

    #[test]
    fn a_typo_finds_its_key() {
        assert_eq!(closest("rate_hx", KEYS), Some("rate_hz"));
        assert_eq!(closest("ring", KEYS), Some("rings"));
        assert_eq!(closest("colums", KEYS), Some("columns"));
        assert_eq!(closest("RINGS", KEYS), Some("rings"));
        assert_eq!(closest("range_noise", KEYS), Some("range_noise_m"));
    }

    #[test]
    fn a_shared_prefix_finds_its_kind() {
        let kinds = &["synthetic", "passthrough", "record"];
        assert_eq!(closest("passthru", kinds), Some("passthrough"));
        assert_eq!(closest("synthtic", kinds), Some("synthetic"));
        assert_eq!(closest("recorder", kinds), Some("record"));
    }

    #[test]
    fn an_unrelated_word_finds_nothing() {
        assert_eq!(closest("voxel_size", KEYS), None);
        assert_eq!(closest("x", KEYS), None);
        assert_eq!(closest("anything", &[]), None);
    }

    #[test]
    fn the_fewest_edits_win() {
        assert_eq!(closest("frame", &["frames", "framez_"]), Some("frames"));
    }

    #[test]
    fn hint_lists_candidates_when_nothing_is_close() {
        assert_eq!(
            hint("rate_hx", KEYS, "valid keys are"),
            "; did you mean `rate_hz`?"
        );
        assert_eq!(
            hint("zzz", &["a1", "b2"], "valid keys are"),
            "; valid keys are `a1`, `b2`"
        );
        assert_eq!(hint("zzz", &[], "valid keys are"), "");
    }
}
