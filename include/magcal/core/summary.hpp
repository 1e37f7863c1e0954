// magcal: what an iterative solve (the refinement, the alignment, the joint refinement) reports
// of itself: why it stopped, how many steps it took, its costs. The solver is detail/lm.hpp.
#pragma once

#include <cstdint>

namespace magcal {

/// Why a damped least-squares solve (refinement, alignment, joint refinement) stopped.
enum class Termination : std::uint8_t {
  NotRun,             ///< not refined (the start was not Ok, or the options were invalid)
  GradientTolerance,  ///< the scaled gradient fell below its tolerance (converged)
  StepTolerance,      ///< the step fell below its tolerance, in its own standard deviations
  CostTolerance,      ///< the relative decrease of the cost fell below its tolerance
  NoDescent,          ///< no damped step lowers the cost: a minimum to working precision
  MaxIterations,      ///< the iteration limit came first (Status::NotConverged)
};

constexpr const char* to_string(Termination t) noexcept {
  switch (t) {
    case Termination::NotRun: return "not_run";
    case Termination::GradientTolerance: return "gradient_tolerance";
    case Termination::StepTolerance: return "step_tolerance";
    case Termination::CostTolerance: return "cost_tolerance";
    case Termination::NoDescent: return "no_descent";
    case Termination::MaxIterations: return "max_iterations";
  }
  return "unknown";
}

/// The solver's account of itself (RefineSummary, AlignmentResult and JointResult carry it).
/// Costs in the problem's unit (the sum of its squared residuals or of their loss).
template <typename Scalar>
struct LmSummary {
  int iterations = 0;  ///< iterations that lowered the cost (steps taken)
  Termination termination = Termination::NotRun;
  Scalar initial_cost = Scalar(0), final_cost = Scalar(0);
};

}  // namespace magcal
