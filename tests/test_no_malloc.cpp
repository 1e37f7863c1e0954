// The hot paths touch no heap: add() and solve() of the accumulator, a repeated batch fit on
// a reserved workspace, the refinement (plain and robust) and the automatic choice.
//
// How: this program replaces glibc's allocation entry points (malloc, calloc, realloc,
// aligned_alloc, posix_memalign, memalign; glibc lets a program define them, "Replacing malloc"
// in its manual) with ones that count the calls made while a guard is up and forward to glibc's
// own allocator (__libc_malloc & co.). So the check sees every heap allocation of the process --
// Eigen's, std::vector's, operator new's -- made by the code users link: the shared instances,
// compiled -O3 like theirs (until 2026-12-18 this file compiled its own copy of the library
// under Eigen's EIGEN_RUNTIME_NO_MALLOC guard, the longest translation unit of the build). The
// counter is shown to work first: an Eigen vector, a std::vector and an over-aligned operator
// new (the last two from libstdc++.so, through the replaced entry points), each made under the
// guard, are counted. glibc only (tests/CMakeLists.txt).
#include "catch.hpp"
#include "test_support.hpp"

#include <atomic>
#include <cerrno>
#include <cstddef>
#include <cstdlib>
#include <new>
#include <type_traits>
#include <vector>

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
}

namespace {
std::atomic<bool> g_counting{false};
std::atomic<long> g_allocations{0};
void* volatile g_sink = nullptr;
inline void note_allocation() {
  if (g_counting.load(std::memory_order_relaxed))
    g_allocations.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace

extern "C" {
void* malloc(std::size_t n) noexcept {
  note_allocation();
  return __libc_malloc(n);
}
void* calloc(std::size_t k, std::size_t n) noexcept {
  note_allocation();
  return __libc_calloc(k, n);
}
void* realloc(void* p, std::size_t n) noexcept {
  note_allocation();
  return __libc_realloc(p, n);
}
void* memalign(std::size_t alignment, std::size_t n) noexcept {
  note_allocation();
  return __libc_memalign(alignment, n);
}
void* aligned_alloc(std::size_t alignment, std::size_t n) noexcept {
  note_allocation();
  return __libc_memalign(alignment, n);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t n) noexcept {
  note_allocation();
  if (alignment < sizeof(void*) || (alignment & (alignment - 1)) != 0) return EINVAL;
  void* p = __libc_memalign(alignment, n);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
}

using namespace magcal;

namespace {
/// Counts the allocations made while it lives; guards do not nest.
struct NoMalloc {
  NoMalloc() {
    g_allocations.store(0);
    g_counting.store(true);
  }
  ~NoMalloc() { g_counting.store(false); }
  static long count() { return g_allocations.load(); }
};
}  // namespace

TEST_CASE("the counter sees allocations: Eigen's, std::vector's, an aligned operator new's",
          "[no_malloc]") {
  double sum = 0;
  std::size_t size = 0;
  long eigen = 0, standard = 0, aligned = 0;
  {
    NoMalloc guard;
    Eigen::VectorXd v = Eigen::VectorXd::Ones(100);
    g_sink = v.data();  // the allocation escapes: the optimiser may not elide it
    sum = v.sum();
    eigen = NoMalloc::count();
  }
  {
    NoMalloc guard;
    std::vector<int> w(1000, 1);
    g_sink = w.data();
    size = w.size();
    standard = NoMalloc::count();
  }
  // Over-aligned operator new (libstdc++'s, through aligned_alloc or posix_memalign).
  {
    NoMalloc guard;
    auto* p = new (std::align_val_t(64)) double[8];
    g_sink = p;
    p[0] = 1.0;
    sum += p[0];
    ::operator delete[](p, std::align_val_t(64));
    aligned = NoMalloc::count();
  }
  CHECK(sum == 101.0);
  CHECK(size == 1000u);
  CHECK(eigen >= 1);
  CHECK(standard >= 1);
  CHECK(aligned >= 1);
  // Outside a guard nothing is counted.
  CHECK_FALSE(g_counting.load());
}

TEMPLATE_TEST_CASE("accumulator add(), block add() and solve() do not allocate", "[no_malloc]", magcal::test::F2,
                   magcal::test::D2, magcal::test::F3, magcal::test::D3) {
  using Scalar = typename TestType::Scalar;
  constexpr int Dim = TestType::Dim;
  auto rng = magcal::test::seeded(9000 + Dim, "no malloc");
  const auto truth = sim::random_axis_truth<Dim>(1.0, 0.8, 1.2, rng);
  Eigen::Matrix<double, Dim, Eigen::Dynamic> u;
  if constexpr (Dim == 3) u = sim::cap_directions(1000, 180.0, rng);
  else u = sim::arc_directions(1000, 360.0, rng);
  const auto h = sim::readings<Scalar, Dim>(truth, 1.0, 0.01, u, rng);
  const Eigen::Matrix<Scalar, Eigen::Dynamic, 1> w = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>::Constant(h.cols(), Scalar(0.5));
  TwoStepAccumulator<Scalar, Dim> acc, other, block, block_other;
  TwoStepOptions<Scalar> opt;
  opt.field_strength = Scalar(1);
  FitResult<Scalar, Dim> r, rb;
  {
    NoMalloc guard;
    for (Eigen::Index k = 0; k < 500; ++k) acc.add(h.col(k));
    for (Eigen::Index k = 500; k < h.cols(); ++k) other.add(h.col(k), Scalar(0.5));
    acc.merge(other);
    r = acc.solve(opt);
    acc.set_forgetting_factor(Scalar(0.999));
    acc.add(h.col(0));
    // The block add(), on a matrix's columns and with weights.
    block.add(h.leftCols(500));
    block_other.add(h.rightCols(h.cols() - 500), w.tail(h.cols() - 500));
    block.merge(block_other);
    rb = block.solve(opt);
  }
  CHECK(NoMalloc::count() == 0);
  INFO(r.reason());
  CHECK(r.ok());
  INFO(rb.reason());
  CHECK(rb.ok());
  CHECK(block.count() == h.cols());
  CHECK((rb.calibration.hard_iron() - r.calibration.hard_iron()).norm() < Scalar(10) * Scalar(magcal::test::rounding_floor<Scalar>()));
}

TEMPLATE_TEST_CASE("a batch fit does not allocate, whatever the number of samples", "[no_malloc]",
                   magcal::test::F3, magcal::test::D3, magcal::test::D2) {
  using Scalar = typename TestType::Scalar;
  constexpr int Dim = TestType::Dim;
  auto rng = magcal::test::seeded(9100 + Dim, "batch no malloc");
  const auto truth = sim::random_axis_truth<Dim>(1.0, 0.8, 1.2, rng);
  Eigen::Matrix<double, Dim, Eigen::Dynamic> u;
  if constexpr (Dim == 3) u = sim::cap_directions(1000, 180.0, rng);
  else u = sim::arc_directions(1000, 360.0, rng);
  const auto h = sim::readings<Scalar, Dim>(truth, 1.0, 0.01, u, rng);
  TwoStep<Scalar, Dim> solver;
  // Every solver: the normal equations (Auto here), refined (Normal in float) or not, and the QR.
  for (const TwoStepSolver how : {TwoStepSolver::Auto, TwoStepSolver::Normal, TwoStepSolver::QR}) {
    TwoStepOptions<Scalar> opt;
    opt.solver = how;
    const auto warm = two_step_fit<Scalar, Dim>(h, opt);
    INFO(to_string(how));
    REQUIRE(warm.ok());
    FitResult<Scalar, Dim> r;
    {
      NoMalloc guard;
      r = solver.fit(h, opt);
    }
    CHECK(NoMalloc::count() == 0);
    CHECK(r.ok());
    CHECK(r.calibration.hard_iron() == warm.calibration.hard_iron());
  }
}

// The automatic choice in double only: its float instances are the Python module's
// (instances/), and compiling them here would cost minutes of CI time for the same template.
TEMPLATE_TEST_CASE("the refinement and the automatic choice do not allocate", "[no_malloc]",
                   magcal::test::F3, magcal::test::D3) {
  using Scalar = typename TestType::Scalar;
  constexpr int Dim = TestType::Dim;
  auto rng = magcal::test::seeded(9200 + sizeof(Scalar), "refine no malloc");
  const auto truth = sim::random_soft_iron_truth<Dim>(1.0, 0.1, 0.8, 1.2, rng);
  const auto u = sim::cap_directions(800, 120.0, rng);
  Eigen::Matrix<Scalar, Dim, Eigen::Dynamic> h = sim::readings<Scalar, Dim>(truth, 1.0, 0.01, u, rng);
  h.col(3) += Eigen::Matrix<Scalar, Dim, 1>::Constant(Scalar(0.5));  // a spike
  TwoStepOptions<Scalar> opt;
  opt.field_strength = Scalar(1);
  const auto start = TwoStep<Scalar, Dim, model::Full>().fit(h, opt);
  REQUIRE(start.ok());
  RefineOptions<Scalar> robust;
  robust.loss = Loss::Cauchy;
  AutoOptions<Scalar> ao;
  ao.fit = opt;
  // The second start (refine.hpp) taken every time: the sphere model's fit, plain and robust.
  RefineOptions<Scalar> again;
  again.restart_sigma = Scalar(0);
  RefineOptions<Scalar> robust_again = robust;
  robust_again.restart_sigma = Scalar(0);
  FitResult<Scalar, Dim, model::Full> plain, rob, plain2, rob2;
  AutoFitResult<Scalar, Dim> chosen;
  {
    NoMalloc guard;
    plain = refine<model::Full>(h, start);
    rob = refined_fit<model::Full>(h, opt, robust);
    plain2 = refine<model::Full>(h, start, again);
    rob2 = refined_fit<model::Full>(h, opt, robust_again);
    if constexpr (std::is_same_v<Scalar, double>) chosen = auto_fit<Scalar, Dim>(h, ao);
  }
  CHECK(NoMalloc::count() == 0);
  INFO(plain.reason() << " / " << rob.reason());
  CHECK(plain.ok());
  CHECK(rob.ok());
  CHECK(plain2.refinement.starts == 2);
  CHECK(rob2.refinement.starts == 2);
  CHECK(rob.refinement.start_reweightings > 0);
  if constexpr (std::is_same_v<Scalar, double>) {
    INFO(chosen.reason());
    CHECK(chosen.ok());
    CHECK(chosen.chosen == Model::Full);
  }
}
