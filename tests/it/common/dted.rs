//! Synthetic DTED files: the three header records and data records with valid
//! checksums.

/// A DTED file: the UHL record `uhl` padded with spaces to 80 bytes, a DSI record with
/// the product level `level` at bytes 59..64 and the vertical datum `datum` from byte
/// 141, a blank ACC record, then one data record per longitude column `i < n_lon` of
/// `n_lat` elevation words `word(i, j)` (south to north) with its checksum.
pub fn dted_file(
    uhl: &str,
    level: &[u8; 5],
    datum: &[u8],
    n_lon: usize,
    n_lat: usize,
    word: impl Fn(usize, usize) -> u16,
) -> Vec<u8> {
    let mut out = format!("{uhl:<80}").into_bytes();
    let mut dsi = vec![b' '; 648];
    dsi[..3].copy_from_slice(b"DSI");
    dsi[59..64].copy_from_slice(level);
    dsi[141..141 + datum.len()].copy_from_slice(datum);
    out.extend(dsi);
    let mut acc = vec![b' '; 2700];
    acc[..3].copy_from_slice(b"ACC");
    out.extend(acc);
    for i in 0..n_lon {
        let mut rec = vec![0xAA, 0, (i >> 8) as u8, i as u8];
        rec.extend((i as u16).to_be_bytes());
        rec.extend(0u16.to_be_bytes());
        for j in 0..n_lat {
            rec.extend(word(i, j).to_be_bytes());
        }
        let sum: u32 = rec.iter().map(|&b| b as u32).sum();
        rec.extend(sum.to_be_bytes());
        out.extend(rec);
    }
    out
}
