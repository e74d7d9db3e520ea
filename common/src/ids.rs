//! Id newtypes: a state id cannot be passed where a transition id is expected.
//!
//! ```compile_fail
//! use leap_common::ids::{StateId, TransitionId};
//! fn wants_state(_: StateId) {}
//! wants_state(TransitionId(3));
//! ```

use serde::{Deserialize, Serialize};

macro_rules! id {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(transparent)]
        pub struct $name(pub u32);

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                self.0.fmt(f)
            }
        }
    };
}

id!(
    /// A state of an SMSL machine (dense, in enumeration order).
    StateId
);
id!(
    /// An operation of an SMSL machine (dense, in template order).
    OperationId
);
id!(
    /// A transition of an SMSL machine (dense, by source state then operation).
    TransitionId
);
