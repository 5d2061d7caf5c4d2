//! Runtime-to-compile-time dispatch: the receiver count m of a scenario picks the monomorphised
//! filter and model (`M` in 1..=[`crate::scenario::MAX_RECEIVERS`]).

/// Runs `$body` with the const `$m_const` equal to the runtime count `$m` (1..=8), or evaluates
/// `$otherwise` for any other count.
#[macro_export]
macro_rules! with_receivers {
    ($m:expr, $m_const:ident => $body:expr, _ => $otherwise:expr) => {
        match $m {
            1 => {
                const $m_const: usize = 1;
                $body
            }
            2 => {
                const $m_const: usize = 2;
                $body
            }
            3 => {
                const $m_const: usize = 3;
                $body
            }
            4 => {
                const $m_const: usize = 4;
                $body
            }
            5 => {
                const $m_const: usize = 5;
                $body
            }
            6 => {
                const $m_const: usize = 6;
                $body
            }
            7 => {
                const $m_const: usize = 7;
                $body
            }
            8 => {
                const $m_const: usize = 8;
                $body
            }
            _ => $otherwise,
        }
    };
}
