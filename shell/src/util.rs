//! Small helpers shared by the CLI and the library.

/// Levenshtein distance between two strings, case-insensitive (for "did you mean" suggestions).
pub fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.to_lowercase().chars().collect();
    let b: Vec<char> = b.to_lowercase().chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur = vec![0; b.len() + 1];
    for (i, ca) in a.iter().enumerate() {
        cur[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

/// The candidate closest to `input`, when it is close enough to be a plausible typo
/// (distance at most a third of the candidate's length, at least 2).
pub fn suggest<'a>(input: &str, candidates: &[&'a str]) -> Option<&'a str> {
    let (best, dist) = candidates
        .iter()
        .map(|c| (*c, edit_distance(input, c)))
        .min_by_key(|(_, d)| *d)?;
    (dist <= (best.len() / 3).max(2)).then_some(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggestions() {
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        let ids = ["Hopper-v5", "Walker2d-v5", "Ant-v5"];
        assert_eq!(suggest("hopper-v5", &ids), Some("Hopper-v5"));
        assert_eq!(suggest("Hopper-v4", &ids), Some("Hopper-v5"));
        assert_eq!(suggest("Walker-v5", &ids), Some("Walker2d-v5"));
        assert_eq!(suggest("CartPole-v1", &ids), None);
    }
}
