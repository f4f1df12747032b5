"""Cache hints for the pair kernels: `prefetch_read(ary, i, j)` / `prefetch_write(ary, i, j)` ask
the CPU to bring the line of ary[i, j] into every cache level ahead of its use (LLVM's
llvm.prefetch). A hint changes no value and the address is never dereferenced, so any index,
even one past the array, is safe. Used where the kernels walk memory the hardware prefetchers
do not follow: each grain's spring slots are a row of `slots` entries (96 at Np = 90, a
768-byte stride), of which a grain fills a few."""
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic


def _prefetch(rw):
    @intrinsic
    def prefetch(typingctx, ary, i, j):
        def codegen(context, builder, signature, args):
            aryty = signature.args[0]
            arr = context.make_array(aryty)(context, builder, args[0])
            ptr = cgutils.get_item_pointer(context, builder, aryty, arr, [args[1], args[2]], wraparound=False,
                                           boundscheck=False)
            i8p, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
                                                "llvm.prefetch.p0i8")
            # (address, read 0 / write 1, locality 3: keep in all levels, data cache)
            builder.call(fn, [builder.bitcast(ptr, i8p), i32(rw), i32(3), i32(1)])
            return context.get_dummy_value()
        return types.void(ary, i, j), codegen
    return prefetch


prefetch_read = _prefetch(0)
prefetch_write = _prefetch(1)
