//! A reader for the small CSV files the CLI tests read back.

/// Parses a small comma-separated file with a header row into one map per row (column
/// name → text); no quoting (the test outputs have none).
pub fn read_csv(p: &std::path::Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            head.iter()
                .cloned()
                .zip(l.split(',').map(String::from))
                .collect()
        })
        .collect()
}
