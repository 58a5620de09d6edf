//! MAVLink 2 signing on real links over 127.0.0.1 (port 0, every wait
//! bounded by 5 s).
//!
//! GIVEN a signed `udpin` link and three senders to it: one signing with
//! the same key, one with another key, one unsigned
//! WHEN each sends a known number of frames, then the good sender sends a
//! final marker
//! THEN the receiver yields exactly the good frames (in order), counts the
//! wrong-key frames as bad signatures and the unsigned ones as unsigned,
//! and every frame it sent itself is signed with its link id.

use std::future::Future;
use std::time::Duration;

use mavins_link::dialect::{MavSeverity, MavState};
use mavins_link::outbound;
use mavins_link::signing::{signature_fields, Signer, SigningKey, Verdict};
use mavins_link::{LinkOptions, LinkSigning, LinkUrl, MavLink, MavMessage};

const LIMIT: Duration = Duration::from_secs(5);

async fn within<T>(what: &str, fut: impl Future<Output = T>) -> T {
    match tokio::time::timeout(LIMIT, fut).await {
        Ok(v) => v,
        Err(_) => panic!("{what}: no result within {LIMIT:?}"),
    }
}

fn url(s: &str) -> LinkUrl {
    s.parse().unwrap_or_else(|e| panic!("{s}: {e}"))
}

fn signed(key: &SigningKey, link_id: u8) -> LinkOptions {
    LinkOptions {
        signing: Some(LinkSigning {
            key: key.clone(),
            link_id,
        }),
        ..LinkOptions::default()
    }
}

async fn open(u: &str, o: &LinkOptions) -> MavLink {
    match within(u, MavLink::open_with(&url(u), o)).await {
        Ok(l) => l,
        Err(e) => panic!("{u}: {e}"),
    }
}

fn text(i: usize) -> MavMessage {
    outbound::statustext(MavSeverity::MAV_SEVERITY_INFO, &format!("frame {i}"))
}

#[tokio::test]
async fn a_signed_link_accepts_only_frames_signed_with_its_key() {
    let key = SigningKey::from_bytes(*b"0123456789abcdef0123456789abcdef");
    let other = SigningKey::from_bytes([0x5a; 32]);
    let pending = MavLink::bind(&url("udpin:127.0.0.1:0"), &signed(&key, 7)).expect("bind");
    let port = pending.local_addr().expect("bound").port();
    let rx = within("udpin", pending.connect()).await.expect("udpin");
    let to = format!("udpout:127.0.0.1:{port}");
    let good = open(&to, &signed(&key, 1)).await;
    let wrong = open(&to, &signed(&other, 2)).await;
    let plain = open(&to, &LinkOptions::default()).await;
    let h = outbound::header(255, 190);
    let (n_good, n_wrong, n_plain) = (20usize, 13usize, 11usize);
    // Interleave so that rejections sit between accepted frames.
    for i in 0..n_good.max(n_wrong).max(n_plain) {
        if i < n_good {
            good.send(&h, &text(i)).await.expect("good send");
        }
        if i < n_wrong {
            wrong.send(&h, &text(1000 + i)).await.expect("wrong send");
        }
        if i < n_plain {
            plain.send(&h, &text(2000 + i)).await.expect("plain send");
        }
    }
    let marker = outbound::heartbeat(MavState::MAV_STATE_ACTIVE);
    good.send(&h, &marker).await.expect("marker");
    let mut got = Vec::new();
    loop {
        match within("receive", rx.try_recv()).await {
            Ok(Some((_, m))) if m == marker => break,
            Ok(Some((hdr, m))) => got.push((hdr, m)),
            Ok(None) => {}
            Err(e) => panic!("receive: {e}"),
        }
    }
    let want: Vec<MavMessage> = (0..n_good).map(text).collect();
    let got_msgs: Vec<MavMessage> = got.iter().map(|(_, m)| m.clone()).collect();
    assert_eq!(
        got_msgs, want,
        "exactly the correctly signed frames, in order"
    );
    assert!(got
        .iter()
        .all(|(hdr, _)| hdr.system_id == 255 && hdr.component_id == 190));
    let s = rx.stats();
    println!("receiver stats: {s:?}");
    assert_eq!(s.frames_ok, n_good as u64 + 1);
    assert_eq!(s.bad_signatures, n_wrong as u64);
    assert_eq!(s.unsigned_rejected, n_plain as u64);
    assert_eq!(s.signing_rejected(), (n_wrong + n_plain) as u64);

    // What the signed udpin link sends back is signed with link id 7: check
    // it on a raw socket with an independent verifier.
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").expect("raw socket");
    let raw_port = sock.local_addr().expect("addr").port();
    let back = open(&format!("udpout:127.0.0.1:{raw_port}"), &signed(&key, 7)).await;
    back.send(&outbound::header(1, 191), &marker)
        .await
        .expect("send");
    sock.set_read_timeout(Some(LIMIT)).expect("timeout");
    let mut buf = [0u8; 300];
    // Linux interrupts a recv with SO_RCVTIMEO when the process is stopped
    // and continued (signal(7)), even without a handler: retry.
    let n = loop {
        match sock.recv(&mut buf) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            r => break r.expect("a datagram"),
        }
    };
    let frame = &buf[..n];
    let (link_id, sys, comp, _ts) = signature_fields(frame).expect("signed frame");
    assert_eq!((link_id, sys, comp), (7, 1, 191));
    assert_eq!(Signer::new(&key, 0).verify_frame(frame), Verdict::Accepted);
    assert_eq!(
        Signer::new(&other, 0).verify_frame(frame),
        Verdict::BadSignature
    );
}
