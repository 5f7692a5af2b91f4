//! The counting allocator, installed in this test binary: it counts what
//! is allocated after warm-up, and with `STILLWATER_TRACE_ALLOCATIONS=1`
//! names the code of the first allocation outside iceoryx2's loan and
//! connect.

use runtime::alloc_count::{self, WARMUP_CYCLES};

runtime::count_allocations!();

#[inline(never)]
fn allocates_after_warm_up() -> Vec<u64> {
    std::hint::black_box(vec![7u64; 16])
}

#[test]
fn the_first_allocation_after_warm_up_is_counted_and_named() {
    // One test in this binary: nothing else runs while the variable is set.
    std::env::set_var(alloc_count::TRACE_ENV, "1");
    for _ in 0..WARMUP_CYCLES {
        alloc_count::note_cycle();
    }
    let before = alloc_count::report();
    assert_eq!(before.allocation_counting, "counted");
    let v = allocates_after_warm_up();
    let in_loan = alloc_count::in_iceoryx2_loan(|| std::hint::black_box(Box::new(1u8)));
    let in_connect = alloc_count::in_iceoryx2_connect(|| {
        // nested: the inner scope's allocation is the loan's, the outer's
        // resumes after it
        let a = alloc_count::in_iceoryx2_loan(|| std::hint::black_box(Box::new(2u8)));
        (a, std::hint::black_box(Box::new(3u8)))
    });
    drop((v, in_loan, in_connect));

    let mut counters = serde_json::json!({ "process": "test" });
    alloc_count::annotate(&mut counters);
    let outside = counters["allocations_outside_iceoryx2"].as_u64().unwrap();
    let loans = counters["allocations_in_iceoryx2_loan"].as_u64().unwrap();
    let connects = counters["allocations_in_iceoryx2_connect"]
        .as_u64()
        .unwrap();
    // the test harness may allocate too (its output capture); ours are
    // there, and the loans' and the connect's are told apart
    assert!(outside >= 1, "{counters}");
    assert_eq!((loans, connects), (2, 1), "{counters}");
    let frames = counters["first_allocation_outside_iceoryx2"]
        .as_array()
        .unwrap_or_else(|| panic!("no call stack captured: {counters}"));
    let top: Vec<&str> = frames.iter().take(20).filter_map(|f| f.as_str()).collect();
    assert!(
        top.iter().any(|f| f.contains("allocates_after_warm_up")),
        "the allocating function is not among the top frames: {top:#?}"
    );
    assert!(
        !top.iter().any(|f| f.contains("alloc_count")),
        "the allocator's own frames are left out: {top:#?}"
    );
    assert_eq!(counters["process"], "test");
}
