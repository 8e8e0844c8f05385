//! In-process job events: the workers publish, the SSE streams of
//! `GET /v1/jobs/{id}/events` subscribe (a lagging subscriber skips ahead).

use tokio::sync::broadcast;

#[derive(Clone, Debug)]
pub enum JobEvent {
    /// Stage and fraction of a running job (throttled by the worker).
    Progress { id: String, stage: String, progress: f64 },
    /// The job's row changed status; subscribers re-read it.
    Status { id: String },
}

impl JobEvent {
    pub fn id(&self) -> &str {
        match self {
            JobEvent::Progress { id, .. } | JobEvent::Status { id } => id,
        }
    }
}

pub struct Events {
    tx: broadcast::Sender<JobEvent>,
}

impl Default for Events {
    fn default() -> Self {
        Self {
            tx: broadcast::channel(1024).0,
        }
    }
}

impl Events {
    /// Never blocks; without subscribers the event is dropped.
    pub fn publish(&self, event: JobEvent) {
        let _ = self.tx.send(event);
    }

    pub fn subscribe(&self) -> broadcast::Receiver<JobEvent> {
        self.tx.subscribe()
    }
}
