//! A value of any type kept between runs (an online session's caches: the odometry chain of CPS's
//! tests, stage B's poses), whatever the pose type of the session.

use std::any::Any;
use std::sync::Arc;

/// A kept value; [`Kept::take`] gives it back as the type it was kept as.
#[derive(Clone)]
pub(crate) struct Kept(Arc<dyn Any + Send + Sync>);

impl Kept {
    pub(crate) fn new<T: Any + Send + Sync>(value: T) -> Kept {
        Kept(Arc::new(value))
    }

    /// The value, when it is a `T` (moved out when this is its only holder, else cloned).
    pub(crate) fn take<T: Any + Send + Sync + Clone>(self) -> Option<T> {
        let shared = self.0.downcast::<T>().ok()?;
        Some(Arc::try_unwrap(shared).unwrap_or_else(|shared| (*shared).clone()))
    }
}

impl std::fmt::Debug for Kept {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Kept")
    }
}
