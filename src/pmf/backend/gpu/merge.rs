//! How the op lists of several filters become dispatches: one shader per dispatch,
//! each list's order kept, filters at the same stage sharing a dispatch.

use super::engine::Op;
use super::params::MAX_ITEMS;
use super::shaders::Shader;

/// One dispatch of [`Arena::run`](super::Arena::run): a shader and its (list index,
/// op) items, at most [`MAX_ITEMS`] of them.
pub(super) type Dispatch<'a> = (Shader, Vec<(usize, &'a Op)>);

/// Merges op lists into dispatches (see [`Arena::run`](super::Arena::run)): the next
/// dispatch runs the shader at the head of the longest remaining list (the first such
/// list on ties), for every list whose next op is of that shader, in chunks of at most
/// [`MAX_ITEMS`].
pub(super) fn merge<'a>(work: &'a [(usize, &'a [Op])]) -> Vec<Dispatch<'a>> {
    let mut heads = vec![0usize; work.len()];
    let mut out = Vec::new();
    loop {
        let left = |w: usize| work[w].1.len() - heads[w];
        let Some(first) = (0..work.len())
            .filter(|&w| left(w) > 0)
            .max_by_key(|&w| (left(w), std::cmp::Reverse(w)))
        else {
            return out;
        };
        let sh = work[first].1[heads[first]].shader();
        let mut items = Vec::new();
        for (w, (_, ops)) in work.iter().enumerate() {
            if let Some(op) = ops.get(heads[w]) {
                if op.shader() == sh {
                    items.push((w, op));
                    heads[w] += 1;
                }
            }
        }
        // At most MAX_ITEMS items per dispatch (the item table's length).
        let mut rest = items.as_slice();
        while !rest.is_empty() {
            let (chunk, tail) = rest.split_at(rest.len().min(MAX_ITEMS));
            out.push((sh, chunk.to_vec()));
            rest = tail;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pmf::backend::gpu::engine::Slot;
    use crate::pmf::backend::gpu::params::*;

    fn sum(n: u32) -> Op {
        let p = SumParams {
            n,
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        };
        Op::sum(p, Slot::A, 1)
    }

    fn reduce(out_index: u32) -> Op {
        Op::reduce_sum(ReduceParams {
            n_partials: 1,
            out_index,
            _pad0: 0,
            _pad1: 0,
        })
    }

    fn moments() -> Op {
        let p = MomentParams {
            nx: 3,
            ny: 3,
            hx: 1,
            hy: 1,
            border: 1,
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        };
        Op::moments(p, Slot::B, 2)
    }

    #[test]
    fn merge_keeps_each_lists_order_shares_stages_and_chunks() {
        // 1100 lists at the same stage (sum, reduce, moments) and 3 that start with
        // an extra moments pass: the longest lists go first, so the extra pass runs
        // alone and the rest is shared: 4 stages, the 1100-item ones in chunks of
        // MAX_ITEMS.
        let same = vec![sum(9), reduce(5), moments()];
        let extra = vec![moments(), sum(9), reduce(5), moments()];
        let mut lists: Vec<(usize, Vec<Op>)> = (0..1100).map(|m| (m, same.clone())).collect();
        lists.extend((1100..1103).map(|m| (m, extra.clone())));
        let work: Vec<(usize, &[Op])> = lists.iter().map(|(m, o)| (*m, o.as_slice())).collect();
        let d = merge(&work);
        let chunks = 1103usize.div_ceil(MAX_ITEMS);
        assert_eq!(
            d.len(),
            1 + 3 * chunks,
            "{:?}",
            d.iter().map(|x| (x.0, x.1.len())).collect::<Vec<_>>()
        );
        assert_eq!((d[0].0, d[0].1.len()), (Shader::Moments, 3));
        assert!(d.iter().all(|(_, items)| items.len() <= MAX_ITEMS));
        // Every op once, each list's ops in order.
        let mut seen: Vec<Vec<Shader>> = vec![Vec::new(); work.len()];
        for (sh, items) in &d {
            for &(w, op) in items {
                assert_eq!(op.shader(), *sh);
                seen[w].push(*sh);
            }
        }
        for (w, (_, ops)) in work.iter().enumerate() {
            let want: Vec<Shader> = ops.iter().map(|o| o.shader()).collect();
            assert_eq!(seen[w], want, "list {w}");
        }
    }
}
