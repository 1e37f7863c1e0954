// The hot paths touch no heap: add() and solve() of the accumulator, a repeated batch fit on
// a reserved workspace, the refinement (plain and robust) and the automatic choice. Eigen's run-time guard is on in this file, and is shown to be on: an
// allocation inside the guarded region trips it (eigen_assert is routed to an exception here).
#include <stdexcept>

struct eigen_assert_failure : std::runtime_error {
  using std::runtime_error::runtime_error;
};
#define EIGEN_RUNTIME_NO_MALLOC
#define MAGCAL_TEST_OWN_INSTANTIATIONS
#define eigen_assert(x) \
  do { if (!(x)) throw eigen_assert_failure(#x); } while (false)

#include "catch.hpp"
#include "test_support.hpp"

using namespace magcal;

namespace {
struct NoMalloc {
  NoMalloc() { Eigen::internal::set_is_malloc_allowed(false); }
  ~NoMalloc() { Eigen::internal::set_is_malloc_allowed(true); }
};
}  // namespace

TEST_CASE("the guard is really on", "[no_malloc]") {
  NoMalloc guard;
  CHECK_FALSE(Eigen::internal::is_malloc_allowed());
  CHECK_THROWS_AS(Eigen::VectorXd(100), eigen_assert_failure);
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
  const auto warm = two_step_fit<Scalar, Dim>(h);
  REQUIRE(warm.ok());
  FitResult<Scalar, Dim> r;
  {
    NoMalloc guard;
    r = solver.fit(h);
  }
  CHECK(r.ok());
  CHECK(r.calibration.hard_iron() == warm.calibration.hard_iron());
}

// Double only: this file builds its own instances, and the float ones (run once, passing) cost
// minutes of CI compile time; the refinement's code path is the same template in both.
TEMPLATE_TEST_CASE("the refinement and the automatic choice do not allocate", "[no_malloc]",
                   magcal::test::D3) {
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
    chosen = auto_fit<Scalar, Dim>(h, ao);
  }
  INFO(plain.reason() << " / " << rob.reason() << " / " << chosen.reason());
  CHECK(plain.ok());
  CHECK(rob.ok());
  CHECK(plain2.refinement.starts == 2);
  CHECK(rob2.refinement.starts == 2);
  CHECK(rob.refinement.start_reweightings > 0);
  CHECK(chosen.ok());
  CHECK(chosen.chosen == Model::Full);
}
