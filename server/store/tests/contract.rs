//! The store's contract, run on both backends: SQLite in a temporary directory and
//! PostgreSQL in a throwaway cluster (`PgCluster`), each check on a fresh database.

use std::path::PathBuf;
use std::time::Duration;

use rigstream_store::pg_cluster::PgCluster;
use rigstream_store::{
    AssetRow, JournalRow, PUBLIC_TENANT, SceneRow, Snapshot, Store, StoreError, TokenRow,
};

/// Opens stores on one fresh database: `open()` gives another process's view of it.
trait Fixture {
    fn open(&self) -> Store;
}

struct Sqlite(PathBuf);
impl Fixture for Sqlite {
    fn open(&self) -> Store {
        Store::open(&self.0).expect("open SQLite store")
    }
}

struct Postgres {
    url: String,
    cache: PathBuf,
    n: std::cell::Cell<u32>,
}
impl Fixture for Postgres {
    fn open(&self) -> Store {
        // Each store its own asset cache: a second one reads bytes from the database.
        self.n.set(self.n.get() + 1);
        Store::connect(&self.url, &self.cache.join(self.n.get().to_string()))
            .expect("connect PostgreSQL store")
    }
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rigstream-store-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn block<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap()
        .block_on(f)
}

fn row(scene: &str, seq: u64, kind: &str) -> JournalRow {
    JournalRow {
        scene_id: scene.into(),
        seq,
        after_tick: seq * 10,
        kind: kind.into(),
        body: vec![seq as u8; 5],
        idempotency_key: (seq == 2).then(|| "k2".into()),
        response: vec![1, 2, 3],
    }
}

fn scene(id: &str, tenant: &str) -> SceneRow {
    SceneRow {
        id: id.into(),
        tenant_id: tenant.into(),
        name: format!("scene {id}"),
        tick_rate_hz: 60,
        scenario: format!("# scenario of {id}"),
    }
}

type Check = fn(&dyn Fixture);
const CHECKS: &[(&str, Check)] = &[
    ("tenants, tokens and scenes", tenants_tokens_and_scenes),
    ("assets", assets),
    ("journal and snapshots", journal_and_snapshots),
    ("markers", markers),
    ("leases", leases),
    ("fencing", fencing),
    ("tickets", tickets),
];

#[test]
fn contract_on_sqlite() {
    for (name, check) in CHECKS {
        let dir = temp(&name.replace(' ', "-"));
        check(&Sqlite(dir.clone()));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn contract_on_postgres() {
    let cluster = PgCluster::start().expect("start a throwaway PostgreSQL");
    for (i, (name, check)) in CHECKS.iter().enumerate() {
        let url = cluster.create_database(&format!("c{i}")).unwrap();
        let cache = temp(&format!("pg-{i}"));
        eprintln!("postgres: {name}");
        check(&Postgres {
            url,
            cache: cache.clone(),
            n: 0.into(),
        });
        let _ = std::fs::remove_dir_all(&cache);
    }
}

fn tenants_tokens_and_scenes(f: &dyn Fixture) {
    let s = f.open();
    assert!(s.is_empty().unwrap());
    s.create_tenant("t1", "one").unwrap();
    s.create_tenant("t2", "two").unwrap();
    assert!(!s.is_empty().unwrap());
    assert!(s.tenant_exists("t1").unwrap() && !s.tenant_exists("nobody").unwrap());
    assert!(
        s.create_tenant("t1", "again").is_err(),
        "a tenant id is unique"
    );
    let token = TokenRow {
        id: "tok".into(),
        tenant_id: "t1".into(),
        secret_sha256: "ab".into(),
        scope: 3,
    };
    s.insert_token(&token).unwrap();
    assert_eq!(s.tokens().unwrap(), vec![token]);

    assert_eq!(
        s.insert_scene(&scene("a", "t1"), Some("key")).unwrap(),
        None
    );
    assert_eq!(
        s.insert_scene(&scene("b", "t1"), Some("key")).unwrap(),
        Some("a".into()),
        "a retried key names the scene it made"
    );
    assert_eq!(
        s.insert_scene(&scene("c", "t2"), Some("key")).unwrap(),
        None
    );
    assert_eq!(s.insert_scene(&scene("d", "t1"), None).unwrap(), None);
    s.delete_scene("c").unwrap();
    let other = f.open();
    let live: Vec<_> = other.live_scenes().unwrap();
    let ids: Vec<&str> = live.iter().map(|l| l.row.id.as_str()).collect();
    assert_eq!(ids, ["a", "d"], "oldest first, the deleted one left out");
    assert_eq!(live[0].row, scene("a", "t1"));
    assert_eq!(other.live_scene("a").unwrap(), Some(scene("a", "t1")));
    assert_eq!(other.live_scene("c").unwrap(), None, "deleted");
    assert_eq!(other.live_scene("zz").unwrap(), None);
    assert!(live.iter().all(|l| l.damage.is_none()));

    s.add_scenario_revision("a", "rev 2").unwrap();
    s.record_revision_assets(
        "a",
        &[
            ("fox.glb".into(), "h1".into()),
            ("b.bvh".into(), "h2".into()),
        ],
    )
    .unwrap();
    s.record_revision_assets("a", &[("fox.glb".into(), "other".into())])
        .unwrap();
    assert_eq!(
        other.revision_assets("a").unwrap(),
        vec![
            ("b.bvh".into(), "h2".into()),
            ("fox.glb".into(), "h1".into())
        ],
        "a revision's first resolution is its record"
    );
    s.add_scenario_revision("a", "rev 3").unwrap();
    assert!(
        s.revision_assets("a").unwrap().is_empty(),
        "a new revision records anew"
    );
}

fn asset(tenant: &str, hash: &str, size: u64) -> AssetRow {
    AssetRow {
        tenant_id: tenant.into(),
        hash: hash.into(),
        name: format!("{hash}.glb"),
        format: "glb".into(),
        size_bytes: size,
        unit_scale: 0.01,
    }
}

fn assets(f: &dyn Fixture) {
    let s = f.open();
    s.create_tenant("t1", "one").unwrap();
    s.put_asset(&asset(PUBLIC_TENANT, "pub", 3), b"pub")
        .unwrap();
    s.put_asset(&asset("t1", "own1", 4), b"own1").unwrap();
    std::thread::sleep(Duration::from_millis(5));
    s.put_asset(&asset("t1", "own2", 4), b"own2").unwrap();
    s.put_asset(&asset("t1", "own2", 4), b"own2").unwrap();
    let listed: Vec<String> = s
        .assets_for("t1")
        .unwrap()
        .into_iter()
        .map(|a| a.hash)
        .collect();
    assert_eq!(
        listed,
        ["own2", "own1", "pub"],
        "its own first, newest first"
    );
    assert_eq!(s.assets_for("t1").unwrap()[0], asset("t1", "own2", 4));
    assert_eq!(s.tenant_asset_bytes("t1").unwrap(), 8);
    assert_eq!(s.tenant_asset_bytes("nobody").unwrap(), 0);
    // Another process (on PostgreSQL: another machine's empty cache) reads the bytes.
    let other = f.open();
    assert_eq!(other.asset_bytes("own1").unwrap(), b"own1");
    assert!(matches!(
        other.asset_bytes("missing"),
        Err(StoreError::Io(_))
    ));
}

fn journal_and_snapshots(f: &dyn Fixture) {
    let s = f.open();
    s.create_tenant("t1", "one").unwrap();
    s.insert_scene(&scene("a", "t1"), None).unwrap();
    let acks: Vec<_> = (1..=5)
        .map(|seq| {
            s.append_journal(row(
                "a",
                seq,
                if seq % 2 == 0 { "live" } else { "commands" },
            ))
            .unwrap()
        })
        .collect();
    for ack in acks {
        block(ack).unwrap().expect("committed");
    }
    for tick in (60..=600).step_by(60) {
        s.snapshot(Snapshot {
            scene_id: "a".into(),
            seq: 5,
            tick,
            digest: format!("d{tick}"),
        });
    }
    s.state_snapshot("a", 4, 100, vec![4; 8]);
    s.state_snapshot("a", 5, 200, vec![5; 8]);
    block(s.flush());
    let other = f.open();
    let j = other.journal("a").unwrap();
    assert_eq!(
        j,
        (1..=5)
            .map(|q| row("a", q, if q % 2 == 0 { "live" } else { "commands" }))
            .collect::<Vec<_>>()
    );
    assert_eq!(
        other.tenant_live_bytes("t1").unwrap(),
        10,
        "two live rows of 5 bytes"
    );
    let snap = other.last_snapshot("a", 5).unwrap().unwrap();
    assert_eq!((snap.tick, snap.digest.as_str()), (600, "d600"));
    assert!(other.last_snapshot("a", 4).unwrap().is_none());
    assert_eq!(
        other.last_state_snapshot("a").unwrap(),
        Some((5, 200, vec![5; 8]))
    );
    // A duplicate row fails its commit: not acknowledged, and the store says why.
    let dup = s.append_journal(row("a", 3, "commands")).unwrap();
    assert!(matches!(block(dup), Ok(Err(StoreError::Unavailable(_)))));
    assert!(s.unwritable().is_some());
    block(s.append_journal(row("a", 6, "commands")).unwrap())
        .unwrap()
        .unwrap();
    assert!(s.unwritable().is_none(), "a good commit clears the failure");
    s.delete_scene("a").unwrap();
    assert_eq!(
        s.tenant_live_bytes("t1").unwrap(),
        0,
        "a deleted scene frees its quota"
    );
}

fn markers(f: &dyn Fixture) {
    let s = f.open();
    let a = s
        .add_marker("t1", "take", 2.5, "late", "tok", 2)
        .unwrap()
        .unwrap();
    let b = s
        .add_marker("t1", "take", 1.0, "early", "tok", 2)
        .unwrap()
        .unwrap();
    assert_ne!(a.id, b.id);
    assert!(
        s.add_marker("t1", "take", 3.0, "over", "tok", 2)
            .unwrap()
            .is_none(),
        "the cap"
    );
    assert!(
        s.add_marker("t2", "take", 3.0, "other tenant", "tok", 2)
            .unwrap()
            .is_some()
    );
    let listed = s.markers("t1", "take").unwrap();
    assert_eq!(listed, vec![b.clone(), a.clone()], "by time");
    assert!(s.delete_marker("t1", "take", a.id).unwrap());
    assert!(!s.delete_marker("t1", "take", a.id).unwrap());
    assert!(
        !s.delete_marker("t2", "take", b.id).unwrap(),
        "not another tenant's"
    );
}

fn tickets(f: &dyn Fixture) {
    use rigstream_store::TicketRow;
    let (one, two) = (f.open(), f.open());
    one.create_tenant("t1", "one").unwrap();
    let token = TokenRow {
        id: "tok".into(),
        tenant_id: "t1".into(),
        secret_sha256: "ab".into(),
        scope: 2,
    };
    one.insert_token(&token).unwrap();
    assert_eq!(
        two.token("tok").unwrap(),
        Some(token),
        "a token made by another process"
    );
    assert_eq!(two.token("nope").unwrap(), None);
    let ticket = |n: u32, expires_ms| TicketRow {
        sha256: format!("h{n}"),
        tenant_id: "t1".into(),
        token_id: "tok".into(),
        scope: 2,
        scene_id: "s".into(),
        expires_ms,
    };
    assert!(one.put_ticket(&ticket(1, 2_000), 1_000, 2).unwrap());
    assert!(one.put_ticket(&ticket(2, 1_500), 1_000, 2).unwrap());
    assert!(
        !one.put_ticket(&ticket(3, 2_000), 1_000, 2).unwrap(),
        "the cap"
    );
    let mut other = ticket(9, 2_000);
    other.tenant_id = "t2".into();
    assert!(
        one.put_ticket(&other, 1_000, 2).unwrap(),
        "another tenant's cap is its own"
    );
    assert!(
        one.put_ticket(&ticket(3, 3_000), 1_600, 2).unwrap(),
        "expired ones freed a place"
    );
    assert_eq!(
        two.take_ticket("h1").unwrap(),
        Some(ticket(1, 2_000)),
        "redeemed on another process"
    );
    assert_eq!(one.take_ticket("h1").unwrap(), None, "once");
    assert_eq!(
        one.take_ticket("h2").unwrap(),
        None,
        "dropped when it expired"
    );
    // A token's calls counted over both processes, per one-second window.
    assert!(one.count_call("tok", 100, 3).unwrap());
    assert!(two.count_call("tok", 100, 3).unwrap());
    assert!(one.count_call("tok", 100, 3).unwrap());
    assert!(
        !two.count_call("tok", 100, 3).unwrap(),
        "the fourth call in the window"
    );
    assert!(two.count_call("tok", 101, 3).unwrap(), "a new window");
    assert!(one.count_call("other", 100, 3).unwrap(), "per token");
}

fn leases(f: &dyn Fixture) {
    let (one, two) = (f.open(), f.open());
    let l1 = one
        .acquire_lease("a", "sim-1", 60_000)
        .unwrap()
        .expect("free scene");
    assert_eq!(l1.epoch, 1);
    assert!(
        two.acquire_lease("a", "sim-2", 60_000).unwrap().is_none(),
        "held"
    );
    assert!(one.renew_lease(&l1, 300).unwrap());
    let stored = two.lease("a").unwrap().unwrap();
    assert_eq!((stored.owner.as_str(), stored.epoch), ("sim-1", 1));
    assert!(stored.remaining_ms <= 300);
    std::thread::sleep(Duration::from_millis(400));
    assert_eq!(two.lease("a").unwrap().unwrap().remaining_ms, 0, "expired");
    let l2 = two
        .acquire_lease("a", "sim-2", 60_000)
        .unwrap()
        .expect("expired lease");
    assert_eq!(l2.epoch, 2, "a takeover raises the epoch");
    assert!(
        !one.renew_lease(&l1, 60_000).unwrap(),
        "the old holder cannot renew"
    );
    two.release_lease(&l2).unwrap();
    let l3 = one
        .acquire_lease("a", "sim-1", 60_000)
        .unwrap()
        .expect("released");
    assert_eq!(l3.epoch, 3);
    assert!(one.lease("b").unwrap().is_none());
}

fn fencing(f: &dyn Fixture) {
    let (old, new) = (f.open(), f.open());
    old.create_tenant("t1", "one").unwrap();
    old.insert_scene(&scene("a", "t1"), None).unwrap();
    let l1 = old.acquire_lease("a", "sim-1", 200).unwrap().unwrap();
    block(
        old.append_journal_fenced(row("a", 1, "commands"), &l1)
            .unwrap(),
    )
    .unwrap()
    .expect("the holder writes");
    std::thread::sleep(Duration::from_millis(300));
    let l2 = new.acquire_lease("a", "sim-2", 60_000).unwrap().unwrap();
    // The old holder, resumed after its lease ran out, is refused.
    let refused = block(
        old.append_journal_fenced(row("a", 2, "commands"), &l1)
            .unwrap(),
    )
    .unwrap();
    match refused {
        Err(StoreError::Fenced { scene, epoch }) => assert_eq!((scene.as_str(), epoch), ("a", 1)),
        other => panic!("expected Fenced, got {other:?}"),
    }
    old.snapshot_fenced(
        Snapshot {
            scene_id: "a".into(),
            seq: 2,
            tick: 20,
            digest: "old".into(),
        },
        Some(l1.epoch),
    );
    old.state_snapshot_fenced("a", 2, 20, vec![9], Some(l1.epoch));
    block(old.flush());
    assert!(
        old.unwritable().is_none(),
        "a refused write is not a failing store"
    );
    block(
        new.append_journal_fenced(row("a", 2, "commands"), &l2)
            .unwrap(),
    )
    .unwrap()
    .expect("the new holder writes");
    assert_eq!(new.journal("a").unwrap().len(), 2);
    assert!(
        new.last_snapshot("a", 2).unwrap().is_none(),
        "the old holder's digest dropped"
    );
    assert!(new.last_state_snapshot("a").unwrap().is_none());
}

#[test]
fn postgres_takeover_races_no_acknowledged_row_and_writes_no_fenced_one() {
    let cluster = PgCluster::start().expect("start a throwaway PostgreSQL");
    let url = cluster.create_database("race").unwrap();
    let cache = temp("race");
    let old = Store::connect(&url, &cache.join("1")).unwrap();
    let new = Store::connect(&url, &cache.join("2")).unwrap();
    old.create_tenant("t1", "one").unwrap();
    old.insert_scene(&scene("a", "t1"), None).unwrap();
    let l1 = old.acquire_lease("a", "sim-1", 150).unwrap().unwrap();
    // The old holder writes as fast as it can while its lease runs out and is taken.
    let writer = std::thread::spawn(move || {
        let mut acked = Vec::new();
        for seq in 1..=400u64 {
            let rx = old
                .append_journal_fenced(row("a", seq, "commands"), &l1)
                .unwrap();
            match block(rx).unwrap() {
                Ok(()) => acked.push(seq),
                Err(StoreError::Fenced { .. }) => break,
                Err(e) => panic!("{e}"),
            }
        }
        acked
    });
    let l2 = loop {
        if let Some(l) = new.acquire_lease("a", "sim-2", 60_000).unwrap() {
            break l;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    // What the new owner reads right after its takeover is final for the old epoch.
    let at_takeover = new.journal("a").unwrap().len();
    let acked = writer.join().unwrap();
    assert!(
        !acked.is_empty() && acked.len() < 400,
        "the takeover came mid-run ({} rows acknowledged)",
        acked.len()
    );
    let journal: Vec<u64> = new.journal("a").unwrap().iter().map(|r| r.seq).collect();
    assert_eq!(
        journal, acked,
        "every acknowledged row is there, nothing else"
    );
    assert_eq!(
        at_takeover,
        acked.len(),
        "no old-epoch row landed after the takeover"
    );
    assert_eq!(l2.epoch, 2);
    let _ = std::fs::remove_dir_all(&cache);
}

#[test]
fn postgres_down_is_an_unavailable_error_and_the_store_recovers() {
    let cluster = PgCluster::start().expect("start a throwaway PostgreSQL");
    let url = cluster.create_database("down").unwrap();
    let cache = temp("down");
    let s = Store::connect(&url, &cache).unwrap();
    s.create_tenant("t1", "one").unwrap();
    s.insert_scene(&scene("a", "t1"), None).unwrap();
    cluster.stop().unwrap();
    assert!(matches!(
        s.tenant_exists("t1"),
        Err(StoreError::Unavailable(_))
    ));
    let ack = block(s.append_journal(row("a", 1, "commands")).unwrap()).unwrap();
    assert!(matches!(ack, Err(StoreError::Unavailable(_))), "{ack:?}");
    assert!(s.unwritable().is_some());
    match Store::connect(&url, &cache) {
        Err(StoreError::Unavailable(m)) => assert!(m.contains("cannot reach PostgreSQL"), "{m}"),
        other => panic!("expected Unavailable, got {other:?}"),
    }
    cluster.restart().unwrap();
    assert!(s.tenant_exists("t1").unwrap(), "reconnected");
    block(s.append_journal(row("a", 1, "commands")).unwrap())
        .unwrap()
        .unwrap();
    assert_eq!(s.journal("a").unwrap().len(), 1);
    let _ = std::fs::remove_dir_all(&cache);
}
