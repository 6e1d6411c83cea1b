//! Instantiate, step, terminate and free leave nothing behind: a counting allocator's live
//! bytes are the same after fifty full instance lifetimes (FMI 3.0 and FMI 2.0, a refusal and
//! a failed step among them) as before them.

use std::alloc::{GlobalAlloc, Layout, System};
use std::ffi::{CString, c_void};
use std::path::Path;
use std::sync::atomic::{AtomicIsize, Ordering};

use leafhil_fmu::{fmi2, fmi3};
use leafhil_model::config::{self, Files};

mod support;

struct Counting;
static LIVE: AtomicIsize = AtomicIsize::new(0);

// SAFETY: every call goes to the system allocator unchanged; it is only counted.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LIVE.fetch_add(l.size() as isize, Ordering::SeqCst);
        // SAFETY: forwarded as given: the caller keeps `GlobalAlloc`'s contract.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as isize, Ordering::SeqCst);
        // SAFETY: forwarded as given: the caller keeps `GlobalAlloc`'s contract.
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

struct Disk;
impl Files for Disk {
    fn read(&self, p: &Path) -> std::io::Result<String> {
        std::fs::read_to_string(p)
    }
}

/// One lifetime of each standard's instance: steps, a refused parameter, a failed step, reset.
fn lifetimes(dir: &str, uri: &CString, token: &str) {
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        let c = support::fmi3_instance(dir, token, None);
        assert!(!c.is_null());
        assert_eq!(
            fmi3::fmi3EnterInitializationMode(c, false, 0.0, 0.0, false, 0.0),
            0
        );
        assert_eq!(fmi3::fmi3ExitInitializationMode(c), 0);
        for k in 0..20 {
            assert_eq!(support::step3(c, f64::from(k) * 1e-3, 1e-3).0, 0);
        }
        // A refused value (the message is built and dropped) and an unknown reference.
        assert_eq!(fmi3::fmi3SetFloat64(c, &99_999, 1, &1.0, 1), fmi3::ERROR);
        // 5 m of compression: the model cannot follow; the instance fails, then resets.
        let z = 8; // in:z.z_mm: time, then brake (3), y (3), z.mode
        assert_eq!(fmi3::fmi3SetFloat64(c, &z, 1, &5000.0, 1), 0);
        let mut k = 20;
        while support::step3(c, f64::from(k) * 1e-3, 1e-3).0 == 0 {
            k += 1;
            assert!(k < 200);
        }
        assert_eq!(fmi3::fmi3Reset(c), 0);
        assert_eq!(fmi3::fmi3Terminate(c), 0);
        fmi3::fmi3FreeInstance(c);

        let cb = support::fmi2_no_callbacks();
        let guid = CString::new(token).unwrap();
        let c: *mut c_void =
            fmi2::fmi2Instantiate(c"leak2".as_ptr(), 1, guid.as_ptr(), uri.as_ptr(), &cb, 0, 0);
        assert!(!c.is_null());
        assert_eq!(fmi2::fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), 0);
        assert_eq!(fmi2::fmi2EnterInitializationMode(c), 0);
        assert_eq!(fmi2::fmi2ExitInitializationMode(c), 0);
        for k in 0..20 {
            assert_eq!(fmi2::fmi2DoStep(c, f64::from(k) * 1e-3, 1e-3, 1), 0);
        }
        assert_eq!(fmi2::fmi2Terminate(c), 0);
        fmi2::fmi2FreeInstance(c);
    }
}

#[test]
fn fifty_lifetimes_leave_no_live_bytes_behind() {
    let d = std::env::temp_dir().join(format!("leafhil-fmu-leak-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let text = config::record_text(&Disk, Path::new("../../config/rig_spring.toml")).unwrap();
    std::fs::write(d.join("model.toml"), &text).unwrap();
    let dir = d.display().to_string();
    let uri = CString::new(format!("file://{}", d.display())).unwrap();
    let token = leafhil_fmu::token(&text);
    // One lifetime first: whatever the standard library sets up once is set up.
    lifetimes(&dir, &uri, &token);
    let before = LIVE.load(Ordering::SeqCst);
    for _ in 0..50 {
        lifetimes(&dir, &uri, &token);
    }
    let after = LIVE.load(Ordering::SeqCst);
    let _ = std::fs::remove_dir_all(&d);
    assert_eq!(
        after - before,
        0,
        "{} bytes still live after 50 lifetimes",
        after - before
    );
}
