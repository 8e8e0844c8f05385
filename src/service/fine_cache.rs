//! The fine-model cache of the workers in the job database
//! ([`crate::pipeline::FineCache`] over [`Store::cache_get`] / `cache_put`):
//! whichever node computed a fine model's modes and derivatives first, all
//! nodes reuse them.

use tokio::runtime::Handle;
use tracing::{info, warn};

use super::store::Store;
use crate::pipeline::{FineCache, FineData};

pub struct DbCache {
    store: Store,
    runtime: Handle,
    max_bytes: i64,
}

impl DbCache {
    /// Call on the async side: the pipeline calls back from its own
    /// (non-async) threads and blocks on `runtime` there.
    pub fn new(store: Store, max_bytes: i64) -> Self {
        Self {
            store,
            runtime: Handle::current(),
            max_bytes,
        }
    }
}

impl FineCache for DbCache {
    fn load(&self, key: &str) -> Option<FineData> {
        match self.runtime.block_on(self.store.cache_get(key)) {
            Ok(Some(text)) => match serde_json::from_str(&text) {
                Ok(data) => Some(data),
                Err(e) => {
                    warn!(key, error = %e, "fine cache entry does not parse; recomputing");
                    None
                }
            },
            Ok(None) => None,
            Err(e) => {
                warn!(key, error = %e, "cannot read the fine cache; recomputing");
                None
            }
        }
    }

    fn store(&self, key: &str, data: &FineData) {
        let Ok(text) = serde_json::to_string(data) else { return };
        match self.runtime.block_on(self.store.cache_put(key, &text, self.max_bytes)) {
            Ok(0) => {}
            Ok(evicted) => info!(key, evicted, "fine cache full: evicted the least recently used entries"),
            Err(e) => warn!(key, error = %e, "cannot write the fine cache"),
        }
    }
}
