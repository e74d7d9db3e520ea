//! Work on untrusted input (a submitted job file and its assets) run where
//! its failure cannot take the service down: on a thread of its own, with a
//! stack far deeper than any check needs, and a panic turned into a refusal.
//! The XML depth limit (`leap_scene::assets::xml_depth`) keeps parsers from
//! recursing without bound; this is the second wall, for what a limit missed.

use anyhow::anyhow;

/// The stack of an isolated check. Reserved, not committed: a check that
/// stays shallow touches a few pages of it.
const CHECK_STACK: usize = 256 << 20;

/// Runs `work` on a thread of its own named `name`; a panic comes back as
/// an error naming it as leap's fault, not the caller's.
pub fn isolated<T: Send + 'static>(
    name: &str,
    work: impl FnOnce() -> anyhow::Result<T> + Send + 'static,
) -> anyhow::Result<T> {
    let thread = std::thread::Builder::new()
        .name(name.to_string())
        .stack_size(CHECK_STACK)
        .spawn(work)
        .map_err(|e| anyhow!("cannot start the {name} thread: {e}"))?;
    thread.join().unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no message".into());
        tracing::error!(thread = name, "a check panicked: {what}");
        Err(anyhow!(
            "leap failed while checking this submission ({what}); this is a bug in leap, \
             not in the job file: the service goes on, please report it with the job file"
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_is_a_refusal_and_the_caller_goes_on() {
        let e = isolated::<()>("check", || panic!("index out of range")).unwrap_err();
        assert!(format!("{e}").contains("index out of range"), "{e}");
        assert_eq!(isolated("check", || Ok(7)).unwrap(), 7);
    }

    #[test]
    fn a_deep_recursion_fits_its_stack() {
        // 100,000 frames of ~1 kB overflow a default 2 MB thread stack.
        fn down(n: u32) -> u32 {
            let pad = std::hint::black_box([n as u8; 1024]);
            if n == 0 {
                pad[0] as u32
            } else {
                down(n - 1) + (pad[1] as u32 & 1)
            }
        }
        assert!(isolated("check", || Ok(down(100_000))).is_ok());
    }
}
