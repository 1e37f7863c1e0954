// The list of magcal's explicit instantiations shared by the tests, the CLI and the benchmark
// (see magcal_instances.hpp). Included with MAGCAL_S (float or double), MAGCAL_D (2 or 3),
// MAGCAL_I_COMMON and MAGCAL_I_EXTRAS (which blocks: the extras always for double, for float
// only in the Python module's magcal_instances_float_extras; MAGCAL_I_JOINT, the joint
// refinement, for double 3-D only) and MAGCAL_INSTANCE (`template` in
// instantiate_*.cpp, `extern template` in magcal_instances.hpp) defined. A template that tests
// use in a heavy combination joins with one line here (every scalar and dimension) or in the
// extras.
//
// Only what is not `inline` is kept out of the users' translation units: functions defined in
// a class body (Ekf::update, CramerRao::bound, the accumulator's add()) are still instantiated
// where they are called once optimisation is on (gcc may inline them), so the big wins are the
// out-of-class members (TwoStep::fit, TwoStepAccumulator::solve and its block add_many()) and
// the free function templates (auto_fit, diagnose, crlb, ekf_fit).
#define MAGCAL_I_MATRIX Eigen::Matrix<MAGCAL_S, MAGCAL_D, Eigen::Dynamic>
#define MAGCAL_I_REF Eigen::Ref<const MAGCAL_I_MATRIX>

#if MAGCAL_I_COMMON
#if MAGCAL_D == 3
// The parameter-sized LDLT and symmetric eigen-decomposition (detail/small_dense.hpp), once per
// scalar: Eigen's factorisations were a third of each refinement's compile time.
MAGCAL_INSTANCE class magcal::detail::SmallLdlt<MAGCAL_S>;
MAGCAL_INSTANCE class magcal::detail::SmallSymmetricEigen<MAGCAL_S>;
#endif
// The batch two-step and the streaming accumulator of every model (test_accumulator checks
// every model's block add() in both scalars).
MAGCAL_INSTANCE class magcal::TwoStep<MAGCAL_S, MAGCAL_D, magcal::model::Axis>;
MAGCAL_INSTANCE class magcal::TwoStep<MAGCAL_S, MAGCAL_D, magcal::model::Sphere>;
MAGCAL_INSTANCE class magcal::TwoStep<MAGCAL_S, MAGCAL_D, magcal::model::Full>;
MAGCAL_INSTANCE class magcal::TwoStepAccumulator<MAGCAL_S, MAGCAL_D, magcal::model::Axis>;
MAGCAL_INSTANCE class magcal::TwoStepAccumulator<MAGCAL_S, MAGCAL_D, magcal::model::Sphere>;
MAGCAL_INSTANCE class magcal::TwoStepAccumulator<MAGCAL_S, MAGCAL_D, magcal::model::Full>;

// The Cramer-Rao bound for directions given as a matrix of the same scalar.
#define MAGCAL_I_CRLB(M)                                                                     \
  MAGCAL_INSTANCE magcal::CrlbResult<MAGCAL_S, MAGCAL_D, M>                                  \
  magcal::crlb<M, MAGCAL_S, MAGCAL_D, MAGCAL_I_MATRIX>(                                       \
      const magcal::Calibration<MAGCAL_S, MAGCAL_D>&, MAGCAL_S, MAGCAL_S,                     \
      const Eigen::MatrixBase<MAGCAL_I_MATRIX>&);
MAGCAL_I_CRLB(magcal::model::Axis)
MAGCAL_I_CRLB(magcal::model::Sphere)
MAGCAL_I_CRLB(magcal::model::Full)
#undef MAGCAL_I_CRLB

// The maximum-likelihood refinement and its robust start, every model.
#define MAGCAL_I_REFINE(M)                                                                   \
  MAGCAL_INSTANCE magcal::FitResult<MAGCAL_S, MAGCAL_D, M> magcal::refine<M, MAGCAL_S, MAGCAL_D>( \
      const magcal::detail::SamplesView<MAGCAL_S, MAGCAL_D>::type&,                           \
      const magcal::FitResult<MAGCAL_S, MAGCAL_D, M>&, const magcal::RefineOptions<MAGCAL_S>&); \
  MAGCAL_INSTANCE magcal::FitResult<MAGCAL_S, MAGCAL_D, M>                                   \
  magcal::robust_two_step<M, MAGCAL_S, MAGCAL_D>(                                             \
      const magcal::detail::SamplesView<MAGCAL_S, MAGCAL_D>::type&,                           \
      const magcal::FitResult<MAGCAL_S, MAGCAL_D, M>&, const magcal::TwoStepOptions<MAGCAL_S>&, int);
MAGCAL_I_REFINE(magcal::model::Axis)
MAGCAL_I_REFINE(magcal::model::Sphere)
MAGCAL_I_REFINE(magcal::model::Full)
#undef MAGCAL_I_REFINE


// The EKF baseline, batch.
MAGCAL_INSTANCE magcal::FitResult<MAGCAL_S, MAGCAL_D> magcal::ekf_fit<MAGCAL_S, MAGCAL_D>(
    const MAGCAL_I_MATRIX&, const magcal::EkfOptions<MAGCAL_S, MAGCAL_D>&,
    magcal::Ekf<MAGCAL_S, MAGCAL_D>*);
#endif  // MAGCAL_I_COMMON

// The extras: what the tests, the CLI and the benchmark use in double alone, and the Python
// module in both scalars (other float users compile their own copies).
#if MAGCAL_I_EXTRAS
// Model choice and diagnostics (samples as a matrix, or as the Ref that auto_fit and the CLI pass).
MAGCAL_INSTANCE magcal::AutoFitResult<MAGCAL_S, MAGCAL_D> magcal::auto_fit<MAGCAL_S, MAGCAL_D>(
    const MAGCAL_I_REF&, const magcal::AutoOptions<MAGCAL_S>&);
#define MAGCAL_I_MODEL_FIT(M)                                                                \
  MAGCAL_INSTANCE magcal::FitResult<MAGCAL_S, MAGCAL_D, M> magcal::model_fit<M, MAGCAL_S, MAGCAL_D>( \
      const MAGCAL_I_REF&, const magcal::AutoOptions<MAGCAL_S>&);
MAGCAL_I_MODEL_FIT(magcal::model::Axis)
MAGCAL_I_MODEL_FIT(magcal::model::Sphere)
MAGCAL_I_MODEL_FIT(magcal::model::Full)
#undef MAGCAL_I_MODEL_FIT
#define MAGCAL_I_DIAGNOSE(M, SAMPLES)                                                        \
  MAGCAL_INSTANCE magcal::Diagnostics<MAGCAL_S, MAGCAL_D>                                    \
  magcal::diagnose<M, MAGCAL_S, MAGCAL_D, SAMPLES>(                                           \
      const magcal::FitResult<MAGCAL_S, MAGCAL_D, M>&, const Eigen::MatrixBase<SAMPLES>&,    \
      const magcal::DiagnosticOptions<MAGCAL_S>&);
MAGCAL_I_DIAGNOSE(magcal::model::Axis, MAGCAL_I_MATRIX)
MAGCAL_I_DIAGNOSE(magcal::model::Sphere, MAGCAL_I_MATRIX)
MAGCAL_I_DIAGNOSE(magcal::model::Full, MAGCAL_I_MATRIX)
MAGCAL_I_DIAGNOSE(magcal::model::Axis, MAGCAL_I_REF)
MAGCAL_I_DIAGNOSE(magcal::model::Sphere, MAGCAL_I_REF)
MAGCAL_I_DIAGNOSE(magcal::model::Full, MAGCAL_I_REF)
#undef MAGCAL_I_DIAGNOSE

#if MAGCAL_D == 3
// The magnetometer-to-IMU alignment (3-D only): test_alignment and test_broad.
MAGCAL_INSTANCE magcal::AlignmentResult<MAGCAL_S> magcal::align<MAGCAL_S>(
    const magcal::Calibration<MAGCAL_S, 3>&, const magcal::detail::View3X<MAGCAL_S>&,
    const magcal::detail::View3X<MAGCAL_S>&, const magcal::AlignmentOptions<MAGCAL_S>&,
    const magcal::detail::ViewX<MAGCAL_S>&);
MAGCAL_INSTANCE magcal::AlignmentResult<MAGCAL_S> magcal::align_with_imu<MAGCAL_S>(
    const magcal::Calibration<MAGCAL_S, 3>&, const magcal::detail::View3X<MAGCAL_S>&,
    const magcal::detail::View3X<MAGCAL_S>&, const magcal::detail::View3X<MAGCAL_S>&,
    const magcal::detail::ViewX<MAGCAL_S>&, const magcal::AlignmentOptions<MAGCAL_S>&);
#if MAGCAL_I_JOINT
// The joint refinement (double only, the full model): test_joint and test_broad.
MAGCAL_INSTANCE magcal::JointResult<MAGCAL_S> magcal::joint_refine<MAGCAL_S, magcal::model::Full>(
    const magcal::FitResult<MAGCAL_S, 3, magcal::model::Full>&, const magcal::AlignmentResult<MAGCAL_S>&,
    const magcal::detail::View3X<MAGCAL_S>&, const magcal::detail::View3X<MAGCAL_S>&,
    const magcal::JointOptions<MAGCAL_S>&, const magcal::detail::ViewX<MAGCAL_S>&);
#endif
#endif
#endif  // MAGCAL_I_EXTRAS

#undef MAGCAL_I_REF
#undef MAGCAL_I_MATRIX
