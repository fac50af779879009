//! Work spread over host threads in a fixed order, so that sums come out the same whatever the
//! number of threads: [`parallel_map`] and the frame chunk of the frame-parallel evaluations.

/// Frames per chunk of the free mapping's frame-parallel evaluation (§15) and of the
/// frame-parallel §10 geometry. Fixed, so that f, G and their gradients are summed in the same
/// order whatever the number of threads.
pub const FRAME_CHUNK: usize = 256;

/// `f` applied to every item, on up to `threads` scoped threads (contiguous shares), in order.
pub fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    let threads = threads.clamp(1, items.len().max(1));
    if threads == 1 {
        return items.iter().map(f).collect();
    }
    let per = items.len().div_ceil(threads);
    let f = &f;
    std::thread::scope(|scope| {
        let handles: Vec<_> = items
            .chunks(per)
            .map(|part| scope.spawn(move || part.iter().map(f).collect::<Vec<R>>()))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("evaluation thread panicked"))
            .collect()
    })
}
