/* numba's threading-layer entry points for dwskin's kernels compiled ahead of time
   (dwskin/aot_build.py): numba's JIT resolves these symbols to its thread pool when it starts;
   an extension module has none, so here every parallel region runs on the calling thread as
   one division of its whole range. The kernels are compiled with parallel=True as numba's JIT
   compiles them (the loop bodies outlined the same way, so the same machine code and the same
   bits); only who runs the divisions differs. No kernel uses a prange reduction, which would
   need get_thread_id's slots. */
#include <stddef.h>
#include <stdlib.h>
#include <stdint.h>

typedef intptr_t intp;
typedef uintptr_t uintp;
typedef void (*gufunc_loop)(char **args, size_t *dimensions, size_t *steps, void *data);

uintp get_parallel_chunksize(void) { return 0; }
void set_parallel_chunksize(uintp n) { (void)n; }
int get_num_threads(void) { return 1; }
int get_thread_id(void) { return 0; }
uintp get_sched_size(uintp num_threads, uintp num_dim, intp *starts, intp *ends)
{ (void)num_threads; (void)num_dim; (void)starts; (void)ends; return 1; }
intp *allocate_sched(uintp size) { return (intp *)malloc((size ? size : 1) * sizeof(intp)); }
void deallocate_sched(intp *sched) { free(sched); }

static intp *one_division(uintp num_dim, intp *starts, intp *ends, intp *sched)
{
    for (uintp d = 0; d < num_dim; ++d) {
        sched[d] = starts[d];
        sched[num_dim + d] = ends[d];
    }
    return sched;
}
intp *do_scheduling_signed(uintp num_dim, intp *starts, intp *ends, uintp num_threads, intp *sched, intp debug)
{ (void)num_threads; (void)debug; return one_division(num_dim, starts, ends, sched); }
intp *do_scheduling_unsigned(uintp num_dim, intp *starts, intp *ends, uintp num_threads, intp *sched, intp debug)
{ (void)num_threads; (void)debug; return one_division(num_dim, starts, ends, sched); }

void numba_parallel_for(void *fn, char **args, size_t *dimensions, size_t *steps, void *data,
                        size_t inner_ndim, size_t array_count, int num_threads)
{
    (void)inner_ndim; (void)array_count; (void)num_threads;
    ((gufunc_loop)fn)(args, dimensions, steps, data);
}
