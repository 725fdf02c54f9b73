// A step allocates nothing: after the first steps (which size the scratch), steps
// 100-200 of every integrator on the gas and the jelly make no heap allocation.
// Every allocation of the process is counted through replaced global operator new
// and malloc (its own binary, psys_alloc_tests; not built under sanitizers, which
// replace malloc themselves).
#include <gtest/gtest.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <new>
#include <string>

#include "psys/integrator.hpp"
#include "psys/presets.hpp"
#include "psys/simulation.hpp"

namespace {
std::atomic<bool> g_counting{false};
std::atomic<long> g_allocations{0};
inline void count() {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void* malloc(std::size_t n) {
  count();
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t m) {
  count();
  return __libc_calloc(n, m);
}
void* realloc(void* p, std::size_t n) {
  count();
  return __libc_realloc(p, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) {
  count();
  return __libc_memalign(a, n);
}
void* memalign(std::size_t a, std::size_t n) {
  count();
  return __libc_memalign(a, n);
}
int posix_memalign(void** p, std::size_t a, std::size_t n) {
  count();
  *p = __libc_memalign(a, n);
  return *p ? 0 : ENOMEM;
}
}

// operator new goes through malloc above (counted there); replaced so that no
// library's own operator new bypasses it.
void* operator new(std::size_t n) {
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void* operator new(std::size_t n, std::align_val_t a) {
  void* p = nullptr;
  if (posix_memalign(&p, std::max<std::size_t>(std::size_t(a), sizeof(void*)), n ? n : 1) != 0) throw std::bad_alloc();
  return p;
}
void* operator new[](std::size_t n, std::align_val_t a) { return operator new(n, a); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

namespace {

struct Case {
  std::string preset;
  int n;
  psys::IntegratorKind integrator;
};

long allocations_in_steps_100_to_200(const Case& c) {
  psys::PresetOptions po;
  if (c.n > 0) po.n = c.n;
  psys::Scene scene = *psys::make_preset(c.preset, po);
  psys::SimulationOptions o;
  o.integrator = c.integrator;
  psys::Simulation sim(std::move(scene), o);
  for (int k = 0; k < 100; ++k) EXPECT_TRUE(sim.step());
  g_allocations = 0;
  g_counting = true;
  for (int k = 0; k < 100; ++k) {
    const long before = g_allocations.load();
    EXPECT_TRUE(sim.step());
    if (getenv("PSYS_ALLOC_TRACE") && g_allocations.load() != before)
      std::fprintf(stderr, "step %d: %ld\n", 101 + k, g_allocations.load() - before);
  }
  g_counting = false;
  return g_allocations.load();
}

TEST(Allocations, NoStepAllocatesAfterTheFirst) {
  const Case cases[] = {
      {"gas", 4000, psys::IntegratorKind::explicit_euler}, {"gas", 4000, psys::IntegratorKind::symplectic_euler},
      {"gas", 4000, psys::IntegratorKind::midpoint},       {"gas", 4000, psys::IntegratorKind::verlet},
      {"gas", 4000, psys::IntegratorKind::implicit_euler}, {"jelly", 4000, psys::IntegratorKind::implicit_euler},
      {"bodies", 900, psys::IntegratorKind::verlet},       {"chain", 0, psys::IntegratorKind::implicit_euler},
  };
  for (const Case& c : cases) {
    EXPECT_EQ(allocations_in_steps_100_to_200(c), 0)
        << c.preset << " n = " << c.n << ", " << psys::to_string(c.integrator);
  }
}

// The counting works: a vector of 100 doubles is one allocation.
TEST(Allocations, TheCounterSeesAnAllocation) {
  g_allocations = 0;
  g_counting = true;
  {
    std::vector<double> v(100);
    EXPECT_EQ(v.size(), 100u);
  }
  g_counting = false;
  EXPECT_EQ(g_allocations.load(), 1);
}

}  // namespace
