//! Deterministic nuScenes-shaped tokens: the MD5 digest of a record's name, as 32 lowercase hex
//! characters (tables) or as a dashed UUID (map expansion records, like the real map files).

/// 32 lowercase hex characters: the MD5 of `name` (the shape of every nuScenes table token).
pub fn token(name: &str) -> String {
    format!("{:x}", md5::compute(name.as_bytes()))
}

/// A dashed UUID-shaped token (`8-4-4-4-12` hex) from the MD5 of `name`, as in the map expansion.
pub fn uuid_token(name: &str) -> String {
    let h = token(name);
    format!(
        "{}-{}-{}-{}-{}",
        &h[0..8],
        &h[8..12],
        &h[12..16],
        &h[16..20],
        &h[20..32]
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_md5_hex() {
        assert_eq!(token(""), "d41d8cd98f00b204e9800998ecf8427e");
        assert_eq!(token("abc"), "900150983cd24fb0d6963f7d28e17f72");
        assert_eq!(
            token("The quick brown fox jumps over the lazy dog"),
            "9e107d9d372bb6826bd81d3542a419d6"
        );
        let long = "1234567890".repeat(8);
        assert_eq!(token(&long), "57edf4a22be3c955ac49da2e2107b67a");
    }

    #[test]
    fn uuid_shape() {
        let t = uuid_token("map/node/1");
        assert_eq!(t.len(), 36);
        assert_eq!(t.matches('-').count(), 4);
        assert_eq!(t.replace('-', ""), token("map/node/1"));
    }
}
