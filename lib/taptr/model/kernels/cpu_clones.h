// Function multiversioning for the CPU inference kernels whose inner loops
// are dot products: on x86-64 with GCC a function marked TAPTR_CPU_CLONES is
// compiled twice, for the baseline ISA and for x86-64-v3 (AVX2 + FMA), and
// the loader picks the clone the CPU supports. Other compilers and CPUs get
// the plain function. Only mark loops measured to gain: gather-heavy loops
// can get slower.
//
// The helpers such a function calls must be TAPTR_ALWAYS_INLINE: a helper
// left out of line is compiled for the baseline ISA only, and calling it from
// the clone was measured to make the kernel twice as slow.
#pragma once

// Not under ThreadSanitizer: the clones' ifunc resolvers run while the
// dynamic loader relocates, before the sanitizer's runtime has started, and
// crash there.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && defined(__linux__) && \
    !defined(__SANITIZE_THREAD__)
#define TAPTR_CPU_CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define TAPTR_CPU_CLONES
#endif

#if defined(__GNUC__)
#define TAPTR_ALWAYS_INLINE __attribute__((always_inline))
#else
#define TAPTR_ALWAYS_INLINE
#endif
