//! In-process buses on tokio mpsc channels, for tests and simulations.

use tokio::sync::mpsc;

use super::{BusError, FrameSink, FrameSource, Received};
use crate::frame::{Frame, Timestamp};

/// The receiving half of a [`channel`].
#[derive(Debug)]
pub struct ChannelSource {
    rx: mpsc::Receiver<Received>,
}

/// The sending half of a [`channel`]. Frames keep the sender's timestamp,
/// so simulated time passes through unchanged.
#[derive(Debug, Clone)]
pub struct ChannelSink {
    tx: mpsc::Sender<Received>,
}

/// A one-way bus holding up to `capacity` frames (at least 1); a full
/// channel makes `send` wait, like a full socket buffer.
pub fn channel(capacity: usize) -> (ChannelSink, ChannelSource) {
    let (tx, rx) = mpsc::channel(capacity.max(1));
    (ChannelSink { tx }, ChannelSource { rx })
}

impl FrameSource for ChannelSource {
    async fn recv(&mut self) -> Result<Option<Received>, BusError> {
        Ok(self.rx.recv().await)
    }
}

impl FrameSink for ChannelSink {
    async fn send(&mut self, timestamp: Timestamp, frame: &Frame) -> Result<(), BusError> {
        self.tx
            .send(Received {
                timestamp,
                frame: *frame,
            })
            .await
            .map_err(|_| BusError::Closed)
    }

    async fn flush(&mut self) -> Result<(), BusError> {
        Ok(())
    }
}

/// One end of a two-way in-memory bus: what one end sends, the other
/// receives. Unlike CAN, an end does not see its own frames.
#[derive(Debug)]
pub struct ChannelBus {
    source: ChannelSource,
    sink: ChannelSink,
}

impl ChannelBus {
    /// Two connected ends, e.g. one for the simulator and one for the daemon.
    pub fn pair(capacity: usize) -> (Self, Self) {
        let (a_tx, a_rx) = channel(capacity);
        let (b_tx, b_rx) = channel(capacity);
        (
            Self {
                source: b_rx,
                sink: a_tx,
            },
            Self {
                source: a_rx,
                sink: b_tx,
            },
        )
    }

    /// Separate halves, for a loop that receives and sends concurrently.
    pub fn split(self) -> (ChannelSource, ChannelSink) {
        (self.source, self.sink)
    }
}

impl FrameSource for ChannelBus {
    async fn recv(&mut self) -> Result<Option<Received>, BusError> {
        self.source.recv().await
    }
}

impl FrameSink for ChannelBus {
    async fn send(&mut self, timestamp: Timestamp, frame: &Frame) -> Result<(), BusError> {
        self.sink.send(timestamp, frame).await
    }

    async fn flush(&mut self) -> Result<(), BusError> {
        self.sink.flush().await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn pair_delivers_both_ways_and_ends() {
        let (mut sim, mut daemon) = ChannelBus::pair(4);
        let wheel = Frame::standard(0x1A0, &[1, 2]).unwrap();
        let estimate = Frame::standard(0x300, &[3]).unwrap();
        sim.send(Timestamp::from_micros(10), &wheel).await.unwrap();
        daemon
            .send(Timestamp::from_micros(20), &estimate)
            .await
            .unwrap();
        sim.flush().await.unwrap();
        assert_eq!(
            daemon.recv().await.unwrap(),
            Some(Received {
                timestamp: Timestamp::from_micros(10),
                frame: wheel
            })
        );
        assert_eq!(
            sim.recv().await.unwrap(),
            Some(Received {
                timestamp: Timestamp::from_micros(20),
                frame: estimate
            })
        );
        drop(sim);
        assert_eq!(daemon.recv().await.unwrap(), None);
        assert!(matches!(
            daemon.send(Timestamp::default(), &wheel).await,
            Err(BusError::Closed)
        ));
    }

    #[tokio::test]
    async fn zero_capacity_is_clamped_and_order_kept() {
        let (mut tx, mut rx) = channel(0);
        let sender = tokio::spawn(async move {
            for i in 0..100u16 {
                let f = Frame::standard(i, &[]).unwrap();
                tx.send(Timestamp::from_micros(u64::from(i)), &f)
                    .await
                    .unwrap();
            }
        });
        for i in 0..100u16 {
            let r = rx.recv().await.unwrap().unwrap();
            assert_eq!(r.frame.id(), u32::from(i));
        }
        sender.await.unwrap();
        assert_eq!(rx.recv().await.unwrap(), None);
    }
}
