//! Uniqueness of names in a list (point ids, marker names, cavity ids, visits): the first name
//! an earlier one repeats, by index, so that an error can name both entries.

use std::collections::HashMap;
use std::hash::Hash;

/// The first item equal to an earlier one, as `(earlier, later)` indices; `None` when all differ.
pub fn first_repeat<T: Eq + Hash>(items: impl IntoIterator<Item = T>) -> Option<(usize, usize)> {
    let items = items.into_iter();
    let mut seen = HashMap::with_capacity(items.size_hint().0);
    items
        .enumerate()
        .find_map(|(j, n)| seen.insert(n, j).map(|i| (i, j)))
}

#[cfg(test)]
mod tests {
    use super::first_repeat;

    #[test]
    fn the_first_repeat_names_both_places() {
        assert_eq!(first_repeat(["a", "b", "c"]), None);
        assert_eq!(first_repeat(["a", "b", "a", "b"]), Some((0, 2)));
        assert_eq!(first_repeat(["b", "a", "c", "a", "b"]), Some((1, 3)));
        assert_eq!(first_repeat(Vec::<&str>::new()), None);
    }
}
