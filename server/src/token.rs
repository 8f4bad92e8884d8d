//! Upload tokens: a method's secret, made at registration (and at each rotation), shown
//! to its owner once; the server keeps only its SHA-256. The token is 32 random bytes
//! from the operating system, so one unsalted hash suffices (nothing to guess from a
//! dictionary), and a presented token's digest is compared with the stored one in
//! constant time.

use sha2::Digest;
use subtle::ConstantTimeEq;

/// What every token starts with (so a leaked one is easy to recognise in a log or a
/// repository).
pub const PREFIX: &str = "mroi_";

/// A new token: [`PREFIX`] and 64 hexadecimal digits (256 random bits).
pub fn generate() -> Result<String, String> {
    let mut bytes = [0u8; 32];
    getrandom::getrandom(&mut bytes)
        .map_err(|e| format!("the operating system gave no random bytes: {e}"))?;
    Ok(format!("{PREFIX}{}", hex(&bytes)))
}

/// The digest the server stores: SHA-256 of the token, hexadecimal.
pub fn digest(token: &str) -> String {
    sha256_hex(token.as_bytes())
}

/// SHA-256 of `bytes`, hexadecimal (a token's digest, an uploaded file's hash).
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&sha2::Sha256::digest(bytes))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Whether `token` is the one whose digest is `stored`, in time that does not depend on
/// where the digests differ.
pub fn matches(token: &str, stored: &str) -> bool {
    let presented = digest(token);
    presented.len() == stored.len() && bool::from(presented.as_bytes().ct_eq(stored.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_new_each_time_and_only_their_own_digest_matches() {
        let (a, b) = (generate().unwrap(), generate().unwrap());
        assert_ne!(a, b);
        assert!(a.starts_with(PREFIX) && a.len() == PREFIX.len() + 64, "{a}");
        let stored = digest(&a);
        assert!(matches(&a, &stored));
        assert!(!matches(&b, &stored));
        assert!(!matches("", &stored));
        assert!(!matches(&a, ""));
        // SHA-256 of "abc" (FIPS 180-2's example).
        assert_eq!(
            digest("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
