//! The goal vocabulary: every word of the task's goal templates, as learned
//! embeddings (the goals are templated, so no pretrained encoder is needed and
//! nothing is downloaded). Id 0 pads, id 1 stands for a word never seen.

use serde::{Deserialize, Serialize};

/// Words by id (ids 0 and 1 are reserved).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Vocabulary {
    words: Vec<String>,
}

const PAD: i64 = 0;
const UNKNOWN: i64 = 1;

fn words(text: &str) -> impl Iterator<Item = String> + '_ {
    text.split(|c: char| !c.is_alphanumeric() && c != '_')
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
}

impl Vocabulary {
    /// The words of `goals`, sorted.
    pub fn of<'a>(goals: impl IntoIterator<Item = &'a str>) -> Vocabulary {
        let mut all: Vec<String> = goals.into_iter().flat_map(words).collect();
        all.sort();
        all.dedup();
        Vocabulary { words: all }
    }

    /// A vocabulary saved with a model.
    pub fn from_words(words: Vec<String>) -> Vocabulary {
        Vocabulary { words }
    }

    /// The words, in id order from 2.
    pub fn words(&self) -> &[String] {
        &self.words
    }

    /// Embedding rows: the words and the two reserved ids.
    pub fn size(&self) -> i64 {
        self.words.len() as i64 + 2
    }

    /// Word ids of `goal`, cut or padded to `len`.
    pub fn encode(&self, goal: &str, len: usize) -> Vec<i64> {
        let mut ids: Vec<i64> = words(goal)
            .map(|w| {
                self.words
                    .binary_search(&w)
                    .map_or(UNKNOWN, |i| i as i64 + 2)
            })
            .take(len)
            .collect();
        ids.resize(len, PAD);
        ids
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encodes_in_order_with_padding_and_unknowns() {
        let v = Vocabulary::of(["move the gray ring to the blue stand"]);
        assert_eq!(
            v.size(),
            7 + 2,
            "seven words (`the` twice) and the two reserved ids"
        );
        let ids = v.encode("move the purple ring", 6);
        assert_eq!(ids.len(), 6);
        assert_eq!(ids[2], UNKNOWN);
        assert_eq!(&ids[4..], &[PAD, PAD]);
        assert_ne!(
            v.encode("to the blue", 3),
            v.encode("blue the to", 3),
            "order matters"
        );
    }
}
