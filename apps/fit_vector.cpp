// magcal fit --attitude: the vector fit (fit_vector.hpp).
#include "fit_vector.hpp"
#include "fit_json.hpp"
#include "magcal_instances.hpp"  // the small factorisations, compiled once (instances/)

#include <magcal/attitude/mount.hpp>
#include <magcal/core/constants.hpp>
#include <magcal/fit/vector_fit.hpp>

#include <Eigen/Geometry>
#include <Eigen/SVD>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <iostream>
#include <numeric>
#include <vector>

namespace magcal_cli {
namespace {

using Sample = magcal::VectorSample<double>;
using Fit = magcal::VectorFitResult<double>;

/// The longest gap (s) between the two attitude messages a reading's attitude is interpolated
/// between, and between two current reports.
constexpr double kMaxAttitudeGap = 0.5;
constexpr double kMaxCurrentGap = 2.0;

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

/// The column of `table` whose name is one of `names` (case ignored), in their order.
std::optional<std::size_t> find_named(const CsvTable& table, std::initializer_list<const char*> names) {
  for (const char* n : names)
    for (std::size_t c = 0; c < table.header.size(); ++c)
      if (lower(table.header[c]) == n) return c;
  return std::nullopt;
}

nlohmann::json vec_json(const Eigen::Vector3d& v) { return {v(0), v(1), v(2)}; }

/// R = Rz(yaw) Ry(pitch) Rx(roll), body to NED (angles in rad).
Eigen::Quaterniond from_euler(double roll, double pitch, double yaw) {
  return Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
         Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX());
}

/// What the samples were built from, for the JSON.
struct Built {
  std::vector<Sample> samples;
  std::vector<std::size_t> rows;  ///< the table row of each sample
  std::vector<std::size_t> index;  ///< its index among the fitted rows
  nlohmann::json attitude, current, temperature;  ///< their sources
  bool current_used = false, current_implicit = false, temperature_used = false;
  std::int64_t no_attitude = 0, no_current = 0, not_finite = 0;
  double max_current = 0;
};

/// The attitude columns of a CSV table: the ones `spec` names (4: a quaternion w, x, y, z; 3:
/// roll, pitch, yaw), or with `auto` the common names. Sets `euler` and `radians`.
std::string attitude_columns(const CsvTable& table, const std::string& spec, std::vector<std::size_t>& cols,
                             bool& euler, bool& radians) {
  std::vector<std::string> names;
  if (spec == "auto") {
    const std::initializer_list<const char*> q[4] = {{"qw", "q0", "q[0]", "q_w", "quat_w"},
                                                     {"qx", "q1", "q[1]", "q_x", "quat_x"},
                                                     {"qy", "q2", "q[2]", "q_y", "quat_y"},
                                                     {"qz", "q3", "q[3]", "q_z", "quat_z"}};
    const std::initializer_list<const char*> e[3] = {{"roll", "roll_deg", "roll_rad", "att.roll"},
                                                     {"pitch", "pitch_deg", "pitch_rad", "att.pitch"},
                                                     {"yaw", "yaw_deg", "yaw_rad", "att.yaw"}};
    cols.clear();
    for (const auto& n : q)
      if (const auto c = find_named(table, n)) cols.push_back(*c);
    if (cols.size() != 4) {
      cols.clear();
      for (const auto& n : e)
        if (const auto c = find_named(table, n)) cols.push_back(*c);
    }
    if (cols.size() != 4 && cols.size() != 3) {
      std::string header;
      for (const auto& h : table.header) header += (header.empty() ? "" : ", ") + h;
      return "--attitude auto: no attitude columns (qw,qx,qy,qz or q0..q3, or roll,pitch,yaw) in the "
             "header (" + header + "); name them: --attitude qw,qx,qy,qz or --attitude roll,pitch,yaw";
    }
    for (std::size_t c : cols) names.push_back(table.header[c]);
  } else {
    names = split_list(spec);
    if (names.size() != 3 && names.size() != 4)
      return "--attitude must name 4 quaternion columns (qw,qx,qy,qz) or 3 Euler angles (roll,pitch,yaw), "
             "or be auto (got '" + spec + "')";
    cols.clear();
    for (const auto& n : names) {
      const auto c = column_index(table, n);
      if (!c) return "--attitude: no column named '" + n + "' in the header";
      cols.push_back(*c);
    }
  }
  euler = cols.size() == 3;
  radians = euler && std::all_of(names.begin(), names.end(), [](const std::string& n) { return ends_with(lower(n), "_rad"); });
  return {};
}

/// Linear interpolation of a scalar series at `x` (its times `ts` increasing); false outside it
/// or across a gap longer than `max_gap`.
bool interpolate(const std::vector<double>& ts, const std::vector<double>& v, double x, double max_gap, double& out) {
  const auto it = std::lower_bound(ts.begin(), ts.end(), x);
  if (it != ts.end() && *it == x) {
    out = v[static_cast<std::size_t>(it - ts.begin())];
    return true;
  }
  if (it == ts.begin() || it == ts.end()) return false;
  const auto i = static_cast<std::size_t>(it - ts.begin());
  const double t0 = ts[i - 1], t1 = ts[i];
  if (!(t1 - t0 <= max_gap)) return false;
  const double a = (x - t0) / (t1 - t0);
  out = v[i - 1] + a * (v[i] - v[i - 1]);
  return true;
}

/// A time series sorted by time with its non-finite entries dropped (`width` values per time).
void sorted_series(const std::vector<double>& t, const std::vector<double>& v, std::size_t width,
                   std::vector<double>& ts, std::vector<std::size_t>& order) {
  order.clear();
  for (std::size_t i = 0; i < t.size() && width * (i + 1) <= v.size(); ++i) {
    bool finite = std::isfinite(t[i]);
    for (std::size_t k = 0; k < width; ++k) finite = finite && std::isfinite(v[width * i + k]);
    if (finite) order.push_back(i);
  }
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return t[a] < t[b]; });
  // Equal times: the first message stands.
  order.erase(std::unique(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return t[a] == t[b]; }),
              order.end());
  ts.clear();
  for (std::size_t i : order) ts.push_back(t[i]);
}

/// The times (s) of the fitted rows of a log's table (its column t). False when it has none.
bool row_times(const LoadedSamples& loaded, std::vector<double>& times) {
  const auto tcol = time_column(loaded.table);
  if (!tcol) return false;
  times.resize(loaded.rows.size());
  for (std::size_t k = 0; k < loaded.rows.size(); ++k) {
    double x = std::nan("");
    if (!parse_number(loaded.table.cell(loaded.rows[k], *tcol), x)) x = std::nan("");
    times[k] = x;
  }
  return true;
}

/// The attitude of each fitted row: from the CSV columns, or from the log's messages at the
/// row's time. `att[k]` false where none.
std::string attitudes(const VectorRequest& v, const LoadedSamples& loaded, const InputDescription& d,
                      std::vector<Eigen::Matrix3d>& r, std::vector<char>& have, Built& b) {
  const std::size_t n = loaded.rows.size();
  r.assign(n, Eigen::Matrix3d::Identity());
  have.assign(n, 0);
  if (d.format != LogFormat::Csv) {
    const char* topic = d.format == LogFormat::ULog ? "vehicle_attitude" : "ATT";
    if (v.attitude != "auto")
      return "--attitude " + v.attitude + ": a " + std::string(to_string(d.format)) +
             " log's attitude is its own (" + topic + "): use --attitude auto";
    if (d.attitude_t.empty())
      return std::string("--attitude auto: the log has no ") + topic +
             " messages: the vector fit needs the vehicle's attitude (the ellipsoid fit does not: "
             "leave out --attitude)";
    std::vector<double> ts, times;
    std::vector<std::size_t> order;
    sorted_series(d.attitude_t, d.attitude, 4, ts, order);
    // A ULog quaternion far from unit norm (a reset, an unset message) is left out.
    std::vector<Eigen::Quaterniond> q;
    std::vector<double> kept;
    for (std::size_t i : order) {
      const double* a = &d.attitude[4 * i];
      const Eigen::Quaterniond x =
          d.attitude_euler ? from_euler(magcal::deg_to_rad(a[0]), magcal::deg_to_rad(a[1]), magcal::deg_to_rad(a[2]))
                           : Eigen::Quaterniond(a[0], a[1], a[2], a[3]);
      if (!(std::abs(x.norm() - 1) < 0.1)) continue;
      q.push_back(x.normalized());
      kept.push_back(d.attitude_t[i]);
    }
    ts.swap(kept);
    if (!row_times(loaded, times)) return "--attitude auto: the log's readings have no times";
    for (std::size_t k = 0; k < n; ++k) {
      const double x = times[k];
      const auto it = std::lower_bound(ts.begin(), ts.end(), x);
      if (!std::isfinite(x) || it == ts.end() || (it == ts.begin() && *it != x)) continue;
      const auto i = static_cast<std::size_t>(it - ts.begin());
      if (*it == x) {
        r[k] = q[i].toRotationMatrix();
      } else {
        if (!(ts[i] - ts[i - 1] <= kMaxAttitudeGap)) continue;
        r[k] = q[i - 1].slerp((x - ts[i - 1]) / (ts[i] - ts[i - 1]), q[i]).toRotationMatrix();
      }
      have[k] = 1;
    }
    b.attitude = {{"source", d.format == LogFormat::ULog ? "vehicle_attitude.q" : "ATT.Roll,Pitch,Yaw"},
                  {"messages", ts.size()},
                  {"interpolated", "to each reading's time (slerp; none across a gap over 0.5 s)"}};
    return {};
  }
  std::vector<std::size_t> cols;
  bool euler = false, radians = false;
  std::string why = attitude_columns(loaded.table, v.attitude, cols, euler, radians);
  if (!why.empty()) return why;
  double largest = 0;
  for (std::size_t k = 0; k < n; ++k) {
    double a[4] = {0, 0, 0, 0};
    bool finite = true;
    for (std::size_t c = 0; c < cols.size(); ++c)
      finite = parse_number(loaded.table.cell(loaded.rows[k], cols[c]), a[c]) && std::isfinite(a[c]) && finite;
    if (!finite) continue;
    if (euler) {
      largest = std::max({largest, std::abs(a[0]), std::abs(a[1]), std::abs(a[2])});
      const double s = radians ? 1.0 : magcal::deg_to_rad(1.0);
      r[k] = from_euler(s * a[0], s * a[1], s * a[2]).toRotationMatrix();
    } else {
      const Eigen::Quaterniond q(a[0], a[1], a[2], a[3]);
      if (std::abs(q.norm() - 1) > 0.01)
        return "--attitude: line " + std::to_string(loaded.table.line_number(loaded.rows[k])) +
               ": the quaternion (" + format_short(a[0]) + ", " + format_short(a[1]) + ", " + format_short(a[2]) +
               ", " + format_short(a[3]) + ") has norm " + format_short(q.norm()) +
               ", not 1 (columns w, x, y, z in that order)";
      r[k] = q.normalized().toRotationMatrix();
    }
    have[k] = 1;
  }
  if (euler && !radians && largest > 0 && largest <= magcal::pi<double> + 1e-6)
    std::cerr << "magcal fit: warning: --attitude: the Euler angles never exceed pi: radians? (they "
                 "are read as degrees unless every column's name ends in _rad)\n";
  std::vector<std::string> names;
  for (std::size_t c : cols) names.push_back(loaded.table.header[c]);
  b.attitude = {{"source", "columns"}, {"columns", names},
                {"form", euler ? (radians ? "euler_rad" : "euler_deg") : "quaternion_wxyz"}};
  return {};
}

/// The current of each fitted row (`have` false where none), when the vector fit takes one.
std::string currents(const VectorRequest& v, const LoadedSamples& loaded, const InputDescription& d,
                     std::vector<double>& cur, std::vector<char>& have, Built& b) {
  const std::size_t n = loaded.rows.size();
  cur.assign(n, 0.0);
  have.assign(n, 1);
  if (v.current == "none" || (v.current.empty() && d.format == LogFormat::Csv)) return {};
  b.current_implicit = v.current.empty();
  if (d.format != LogFormat::Csv) {
    const char* topic = d.format == LogFormat::ULog ? "battery_status.current_a" : "BAT.Curr (or CURR)";
    if (!v.current.empty() && v.current != "auto")
      return "--current " + v.current + ": a log's current is its battery's (" + topic +
             "): use --current auto, or none";
    if (d.current_t.empty()) {
      if (!b.current_implicit) return std::string("--current auto: the log has no ") + topic + " messages";
      b.current = {{"source", topic}, {"fitted", false}, {"reason", "the log has no battery current"}};
      return {};
    }
    std::vector<double> ts, vs, times;
    std::vector<std::size_t> order;
    sorted_series(d.current_t, d.current, 1, ts, order);
    for (std::size_t i : order) vs.push_back(d.current[i]);
    if (!row_times(loaded, times)) return "--current auto: the log's readings have no times";
    for (std::size_t k = 0; k < n; ++k) have[k] = interpolate(ts, vs, times[k], kMaxCurrentGap, cur[k]) ? 1 : 0;
    b.current = {{"source", topic}, {"messages", ts.size()}};
    b.current_used = true;
    return {};
  }
  std::optional<std::size_t> col = v.current == "auto"
                                       ? find_named(loaded.table, {"current", "current_a", "curr", "battery_current",
                                                                   "bat.curr", "throttle"})
                                       : column_index(loaded.table, v.current);
  if (!col)
    return v.current == "auto" ? "--current auto: no current column (current, current_a, curr, battery_current, "
                                 "throttle) in the header; name it: --current COL"
                               : "--current: no column named '" + v.current + "' in the header";
  for (std::size_t k = 0; k < n; ++k)
    have[k] = parse_number(loaded.table.cell(loaded.rows[k], *col), cur[k]) && std::isfinite(cur[k]) ? 1 : 0;
  b.current = {{"source", "column"}, {"column", loaded.table.header[*col]}};
  b.current_used = true;
  return {};
}

/// The samples of the fitted rows that have an attitude (and a current and temperature where
/// the fit takes them).
std::string build_samples(const VectorRequest& v, const LoadedSamples& loaded, const InputDescription& d, Built& b) {
  std::vector<Eigen::Matrix3d> r;
  std::vector<char> have_r, have_i;
  std::vector<double> cur;
  std::string why = attitudes(v, loaded, d, r, have_r, b);
  if (why.empty()) why = currents(v, loaded, d, cur, have_i, b);
  if (!why.empty()) return why;
  std::optional<std::size_t> tcol;
  if (!v.temperature.empty()) {
    if (d.format != LogFormat::Csv)
      return "--temperature names a CSV column; a log's temperature is not read (write the log to CSV "
             "with a temperature column)";
    tcol = column_index(loaded.table, v.temperature);
    if (!tcol) return "--temperature: no column named '" + v.temperature + "' in the header";
    b.temperature = {{"source", "column"}, {"column", v.temperature}};
    b.temperature_used = true;
  }
  const std::size_t n = loaded.rows.size();
  for (std::size_t k = 0; k < n; ++k) {
    if (!have_r[k]) {
      ++b.no_attitude;
      continue;
    }
    if (b.current_used && !have_i[k]) {
      ++b.no_current;
      continue;
    }
    Sample s;
    s.reading = Eigen::Vector3d(loaded.values[3 * k], loaded.values[3 * k + 1], loaded.values[3 * k + 2]);
    s.attitude = r[k];
    s.current = cur[k];
    if (tcol && !(parse_number(loaded.table.cell(loaded.rows[k], *tcol), s.temperature) &&
                  std::isfinite(s.temperature))) {
      ++b.not_finite;
      continue;
    }
    b.samples.push_back(s);
    b.rows.push_back(loaded.rows[k]);
    b.index.push_back(k);
    b.max_current = std::max(b.max_current, std::abs(s.current));
  }
  if (b.samples.empty() && b.no_attitude > 0)
    return d.format == LogFormat::Csv
               ? "--attitude: no row has a finite attitude"
               : "--attitude auto: the log's attitude messages do not cover its magnetometer's readings "
                 "(none within 0.5 s of a reading)";
  return {};
}

/// The heading error of a body-frame field `body` under attitude `r` against the model's
/// horizontal direction (deg, signed).
double heading_error_deg(const Eigen::Matrix3d& r, const Eigen::Vector3d& body, const Eigen::Vector3d& field) {
  const Eigen::Vector3d n = r * body;
  return magcal::angle_diff_deg(magcal::rad_to_deg(std::atan2(field(1), field(0))),
                                magcal::rad_to_deg(std::atan2(n(1), n(0))));
}

/// RMS and largest |heading error| and the RMS of |body - R'B| over the samples, for the
/// body-frame fields `body(k)`.
template <typename Body>
nlohmann::json figures(const std::vector<Sample>& s, const Eigen::Vector3d& field, const Body& body) {
  double h2 = 0, hmax = 0, r2 = 0;
  for (std::size_t k = 0; k < s.size(); ++k) {
    const Eigen::Vector3d x = body(k);
    const double e = heading_error_deg(s[k].attitude, x, field);
    h2 += e * e;
    hmax = std::max(hmax, std::abs(e));
    r2 += (x - s[k].attitude.transpose() * field).squaredNorm();
  }
  const double n = std::max<double>(1, static_cast<double>(s.size()));
  return {{"heading_rms_deg", std::sqrt(h2 / n)}, {"heading_max_deg", hmax},
          {"residual_rms", std::sqrt(r2 / n)}, {"residual_percent", 100 * std::sqrt(r2 / n) / field.norm()}};
}

/// The ellipsoid fit `e` (the same rows, its hard_iron and correction) against the model field
/// after the rotation that best takes its sensor frame to the body frame (Kabsch: the SVD of
/// sum x u', x = W (h - b), u = R'B).
nlohmann::json ellipsoid_figures(const nlohmann::json& e, const std::vector<Sample>& s, const Eigen::Vector3d& field) {
  nlohmann::json out = {{"status", e.value("status", "")}, {"model", e.value("model", "")},
                        {"reason", e.value("reason", "")}};
  if (e.value("status", "") != "ok" || !e["hard_iron"].is_array() || s.empty()) return out;
  Eigen::Vector3d b;
  Eigen::Matrix3d w;
  for (int i = 0; i < 3; ++i) {
    b(i) = e["hard_iron"][std::size_t(i)].get<double>();
    for (int c = 0; c < 3; ++c) w(i, c) = e["correction"][std::size_t(i)][std::size_t(c)].get<double>();
  }
  Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
  for (const Sample& x : s) h += (w * (x.reading - b)) * (x.attitude.transpose() * field).transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1 : 1;
  const Eigen::Matrix3d q = svd.matrixV() * d * svd.matrixU().transpose();
  out.update(figures(s, field, [&](std::size_t k) -> Eigen::Vector3d { return q * (w * (s[k].reading - b)); }));
  out["rotation_deg"] = magcal::rad_to_deg(Eigen::AngleAxisd(q).angle());
  out["hard_iron"] = e["hard_iron"];
  return out;
}

nlohmann::json rotation_json(const magcal::StandardRotation* r) {
  if (!r) return nullptr;
  return {{"value", r->value}, {"name", r->name}};
}

/// detect_mount() over the samples with the fit's coverage weights.
nlohmann::json mount_json(const std::vector<Sample>& s, const Eigen::Vector3d& field,
                          const magcal::VectorFitOptions<double>& o, magcal::Autopilot list) {
  std::vector<double> w;
  magcal::coverage_weights(s.data(), s.size(), field, w);
  magcal::VectorAccumulator<double> acc(field, o);
  for (std::size_t k = 0; k < s.size(); ++k)
    acc.add(s[k].reading, s[k].attitude, s[k].current, s[k].temperature, w[k] * s[k].weight);
  const auto m = magcal::detect_mount(acc, list);
  nlohmann::json out = {{"code", magcal::to_string(m.code)}, {"list", magcal::to_string(list)}};
  if (m.code == magcal::MountCode::FitFailed) {
    out["reason"] = m.fit.reason();
    return out;
  }
  if (m.code == magcal::MountCode::Reflection) return out;
  out["best"] = rotation_json(m.best);
  out["runner_up"] = rotation_json(m.runner_up);
  out["cost_ratio"] = std::isfinite(m.cost_ratio) ? nlohmann::json(m.cost_ratio) : nlohmann::json();
  out["min_ratio"] = 2.0;
  out["polar"] = rotation_json(m.polar.best);
  out["polar_deg"] = m.polar.best_deg;
  out["extra_deg"] = m.extra_deg;
  out["frame"] = "the readings' frame to the vehicle's";
  return out;
}

/// A fit without the current term whose residual follows a current the log holds (its battery,
/// or a CSV column found by its name): the largest correlation over the axes, and where the
/// current came from; null when there is no such current.
nlohmann::json current_suggestion(const VectorRequest& v, const LoadedSamples& loaded, const InputDescription& d,
                                  const Built& b, const Fit& f, const Eigen::Vector3d& field) {
  VectorRequest any = v;
  any.current = "auto";
  Built scratch;
  std::vector<double> cur;
  std::vector<char> have;
  if (!currents(any, loaded, d, cur, have, scratch).empty() || !scratch.current_used) return nullptr;
  // Correlation of each axis's residual h - M u - b - d (T - T0) with the current.
  double n = 0, si = 0, sii = 0;
  Eigen::Vector3d sr = Eigen::Vector3d::Zero(), srr = Eigen::Vector3d::Zero(), sri = Eigen::Vector3d::Zero();
  for (std::size_t k = 0; k < b.samples.size(); ++k) {
    const std::size_t row = b.index[k];
    if (!have[row]) continue;
    const Sample& s = b.samples[k];
    Eigen::Vector3d r = s.reading - f.m * (s.attitude.transpose() * field) - f.hard_iron;
    if (f.temperature_fitted) r -= f.temperature * (s.temperature - f.reference_temperature);
    const double i = cur[row];
    n += 1, si += i, sii += i * i;
    sr += r, srr += r.cwiseProduct(r), sri += r * i;
  }
  if (n < 30) return nullptr;
  const double vi = sii / n - (si / n) * (si / n);
  double best = 0;
  for (int a = 0; a < 3; ++a) {
    const double vr = srr(a) / n - (sr(a) / n) * (sr(a) / n);
    const double c = sri(a) / n - (sr(a) / n) * (si / n);
    if (vi > 0 && vr > 0) best = std::max(best, std::abs(c) / std::sqrt(vi * vr));
  }
  nlohmann::json out = scratch.current;
  out["correlation"] = best;
  out["readings"] = n;
  return out;
}

/// The vector fit's "vector" object for an Ok fit `f` against `field` (the one it used).
nlohmann::json fit_details(const Fit& f, const std::string& unit) {
  nlohmann::json x;
  x["m"] = matrix_json<3>(f.m);
  Eigen::Matrix3d ms;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) ms(r, c) = f.sigma(6 * r + c);
  x["m_sigma"] = matrix_json<3>(ms);
  x["hard_iron_sigma"] = vec_json(f.hard_iron_sigma());
  if (f.current_fitted) {
    x["current"]["coefficient"] = vec_json(f.current);
    x["current"]["sigma"] = vec_json(f.current_sigma());
    x["current"]["unit"] = unit + " per unit of current";
  }
  if (f.temperature_fitted) {
    x["temperature"]["coefficient"] = vec_json(f.temperature);
    x["temperature"]["sigma"] = vec_json(f.temperature_sigma());
    x["temperature"]["reference"] = f.reference_temperature;
    x["temperature"]["unit"] = unit + " per unit of temperature";
  }
  x["residual_rms"] = f.residual_rms();
  x["coverage"] = f.coverage;
  x["spread"] = f.spread;
  x["condition"] = f.condition;
  return x;
}

}  // namespace

void add_vector_options(CLI::App& cmd, VectorRequest& v) {
  auto* att = cmd.add_option(
      "--attitude", v.attitude,
      "the vector fit against the model field with the logged attitude: qw,qx,qy,qz (a quaternion "
      "body to NED), roll,pitch,yaw (degrees, yaw-pitch-roll; radians when every name ends in _rad), "
      "or auto (a log's vehicle_attitude or ATT; a CSV's qw..qz, q0..q3 or roll,pitch,yaw)");
  cmd.add_option("--current", v.current,
                 "with --attitude: the current (or throttle) column of a fitted current term c i, auto "
                 "(a log's battery current, the default for a log; a CSV's current/curr/throttle), or none")
      ->needs(att);
  cmd.add_option("--temperature", v.temperature, "with --attitude: the temperature column of a term d (T - T0)")
      ->needs(att);
  cmd.add_option("--field-ned", v.field_ned,
                 "with --attitude: the reference field N,E,D in the data's unit (instead of the model's)")
      ->needs(att);
  cmd.add_option("--attitude-sigma", v.attitude_sigma_deg,
                 "with --attitude: the logged attitude's error (deg per axis; default 0): corrects the "
                 "bias it puts in M and the hard iron")
      ->needs(att);
  cmd.add_flag("--fit-yaw-offset", v.yaw_offset,
               "with --attitude: also fit a constant error of the logged yaw (a yaw that drifts, or that "
               "came from this magnetometer)")
      ->needs(att);
  cmd.add_option("--rotations", v.rotations,
                 "with --attitude: the list of standard rotations the mount is chosen from: ardupilot, "
                 "px4, auto (the default: PX4's for a ULog, else ArduPilot's)")
      ->check(CLI::IsMember({"ardupilot", "px4", "auto"}))
      ->needs(att);
}

std::string prepare_vector_fit(VectorRequest& v, int dim, bool accel, std::optional<double>& field,
                               std::string& window) {
  if (dim != 3) return "--attitude needs a 3-axis fit (--dim 3)";
  if (accel) return "--attitude and --accel exclude each other (the attitude already aligns the fit)";
  if (!(v.attitude_sigma_deg >= 0 && v.attitude_sigma_deg < 5.7))
    return "--attitude-sigma must lie in [0, 5.7) deg (got " + format_short(v.attitude_sigma_deg) + ")";
  if (!v.field_ned.empty()) {
    const auto parts = split_list(v.field_ned);
    if (parts.size() != 3 || !parse_number(parts[0], v.field(0)) || !parse_number(parts[1], v.field(1)) ||
        !parse_number(parts[2], v.field(2)) || !v.field.allFinite() || !(v.field.norm() > 0))
      return "--field-ned must be N,E,D: three finite numbers, not all zero (got '" + v.field_ned + "')";
    if (field) return "--field-ned and --field exclude each other (--field-ned gives the strength too)";
    field = v.field.norm();
  } else if (field) {
    return "--attitude needs the field's direction, which --field does not give: --field-ned N,E,D, or "
           "--location/--date (or a log's GPS) for the model's";
  }
  if (window.empty()) window = "all";
  return {};
}

std::string vector_fit_json(const VectorRequest& v, const LoadedSamples& loaded,
                            const InputDescription& description, const nlohmann::json& model_field,
                            const std::string& unit, nlohmann::json& j, bool& ok) {
  ok = false;
  Eigen::Vector3d field = v.field;
  nlohmann::json field_source = "given";
  if (v.field_ned.empty()) {
    const double mg = milligauss_per_unit(unit);
    if (model_field.is_null() || !(mg > 0))
      return "--attitude needs the field vector: --location LAT,LON,ALT_M --date YYYY-MM-DD, a log "
             "with GPS, or --field-ned N,E,D";
    const double per_nt = 1.0 / (100.0 * mg);  // the data's unit per nT
    field = per_nt * Eigen::Vector3d(model_field["north"].get<double>(), model_field["east"].get<double>(),
                                     model_field["down"].get<double>());
    field_source = model_field["model"];
  }
  Built b;
  std::string why = build_samples(v, loaded, description, b);
  if (!why.empty()) return why;

  magcal::VectorFitOptions<double> o;
  o.current = b.current_used;
  o.temperature = b.temperature_used;
  o.attitude_sigma_rad = magcal::deg_to_rad(v.attitude_sigma_deg);
  const auto run = [&](const magcal::VectorFitOptions<double>& opt, Eigen::Vector3d& used, double& offset) {
    used = field;
    offset = 0;
    if (!v.yaw_offset) return magcal::vector_fit(b.samples.data(), b.samples.size(), field, opt);
    const auto y = magcal::fit_yaw_offset(b.samples.data(), b.samples.size(), field, opt);
    offset = y.offset_deg;
    const double a = magcal::deg_to_rad(offset);
    used = Eigen::AngleAxisd(a, Eigen::Vector3d::UnitZ()) * field;
    return y.fit;
  };
  Eigen::Vector3d used;
  double offset = 0;
  Fit f = run(o, used, offset);
  // A current the user did not ask for that does not vary apart from the attitude: left out.
  if (!f.ok() && b.current_implicit && f.why().code == magcal::VectorCode::CurrentUnexcited) {
    b.current["fitted"] = false;
    b.current["reason"] = f.reason();
    std::cerr << "magcal fit: warning: the log's current is not fitted (" << f.reason() << ")\n";
    o.current = false;
    b.current_used = false;
    f = run(o, used, offset);
  }
  if (b.current_used) b.current["fitted"] = f.current_fitted;
  ok = f.ok();
  // A mirrored M (the library's Degenerate, reason reflection): the motion left it undetermined,
  // or an axis is wired reversed; the message says what to do.
  const double det = f.m.determinant();
  const bool reflection = f.why().code == magcal::VectorCode::Reflection;

  const nlohmann::json ellipsoid = std::move(j);
  j = nlohmann::json::object();
  j["status"] = magcal::to_string(f.status);
  j["reason"] = f.reason();
  j["reason_code"] = magcal::to_string(f.why().code);
  if (reflection) {
    j["reason"] = "the fitted M has determinant " + format_short(det) +
                  " <= 0, a reflection no sensor gives: the motion does not determine it (the body-frame "
                  "field's smallest spread " + format_short(f.spread) + " of |B|, " +
                  format_short(100 * f.coverage) + " % of the directions visited; bank and pitch the "
                  "vehicle), or an axis is reversed";
    j["reason_code"] = "reflection";
  }
  j["model"] = magcal::to_string(magcal::Model::Aligned);
  j["dim"] = 3;
  j["samples"] = static_cast<std::int64_t>(b.samples.size());
  nlohmann::json x;
  if (reflection) {  // what was refused, for the diagnosis
    x["m"] = matrix_json<3>(f.m);
    x["coverage"] = f.coverage;
    x["spread"] = f.spread;
    x["fit"] = figures(b.samples, used, [&](std::size_t k) -> Eigen::Vector3d {
      return f.correct(b.samples[k].reading, b.samples[k].current, b.samples[k].temperature);
    });
  }
  if (ok) {
    const auto cal = f.calibration();
    j["hard_iron"] = vec_json(cal.hard_iron());
    j["correction"] = matrix_json<3>(cal.correction());
    j["field"] = used.norm();
    x = fit_details(f, unit);
  } else {
    j["hard_iron"] = nullptr;
    j["correction"] = nullptr;
    j["field"] = nullptr;
  }
  x["field_ned"] = vec_json(field);
  x["field_source"] = field_source;
  x["attitude"] = b.attitude;
  x["attitude"]["sigma_deg"] = v.attitude_sigma_deg;
  x["current"].update(b.current.is_null() ? nlohmann::json{{"fitted", false}} : b.current);
  if (b.temperature_used) x["temperature"].update(b.temperature);
  x["rows_without_attitude"] = b.no_attitude;
  x["rows_without_current"] = b.no_current;
  x["rows_not_finite"] = b.not_finite;
  if (v.yaw_offset) x["yaw_offset_deg"] = offset;
  if (ok) {
    x["fit"] = figures(b.samples, used, [&](std::size_t k) -> Eigen::Vector3d {
      return f.correct(b.samples[k].reading, b.samples[k].current, b.samples[k].temperature);
    });
    x["fit"]["against"] = "the logged attitude";
    // What an Ok fit may still hide: too few readings, or a residual well above a sensor's noise.
    nlohmann::json warnings = nlohmann::json::array();
    const int p = 4 + (f.current_fitted ? 1 : 0) + (f.temperature_fitted ? 1 : 0);
    if (f.samples < 10 * p)
      warnings.push_back("only " + std::to_string(f.samples) + " readings for " + std::to_string(p) +
                         " parameters per axis: the fit follows their noise");
    const double residual = x["fit"]["residual_percent"].get<double>();
    if (residual > 5)
      warnings.push_back("the residual against the model field is " + format_short(residual) +
                         " % of |B|: the model does not explain the readings (interference from a current "
                         "that is not logged, the readings' and the attitude's times apart, a wrong place "
                         "or date)");
    if (!f.current_fitted) {
      const nlohmann::json suggested = current_suggestion(v, loaded, description, b, f, used);
      if (!suggested.is_null()) {
        x["current"]["suggested"] = suggested;
        const double c = suggested["correlation"].get<double>();
        if (c > 0.3)
          warnings.push_back("the residual follows the current of " +
                             suggested.value("column", suggested.value("source", std::string("the log"))) +
                             " (correlation " + format_short(c) + "): fit its term with --current " +
                             (description.format == LogFormat::Csv ? suggested.value("column", std::string("COL"))
                                                                   : std::string("auto")));
      }
    }
    for (const auto& w : warnings) std::cerr << "magcal fit: warning: " << w.get<std::string>() << '\n';
    x["warnings"] = warnings;
    if (f.current_fitted) {
      magcal::VectorFitOptions<double> plain = o;
      plain.current = false;
      Eigen::Vector3d u;
      double ignored = 0;
      const Fit g = run(plain, u, ignored);
      x["without_current"] = {{"status", magcal::to_string(g.status)}};
      if (g.ok())
        x["without_current"].update(figures(b.samples, u, [&](std::size_t k) -> Eigen::Vector3d {
          return g.correct(b.samples[k].reading, 0, b.samples[k].temperature);
        }));
    }
    const auto rep = magcal::interference_report(f, b.max_current, used.norm());
    x["interference"] = {{"max_current", rep.max_current},
                         {"field_at_max_current", vec_json(rep.field_at_max_current)},
                         {"current_percent", rep.current_percent},
                         {"band", f.current_fitted ? nlohmann::json(magcal::to_string(rep.band)) : nlohmann::json()},
                         {"bands", "compassmot: under 30 % fine, 30-60 % grey, over 60 % bad (move the compass)"}};
    if (f.temperature_fitted) {
      x["interference"]["temperature_coefficient"] = vec_json(rep.temperature_coefficient);
      x["interference"]["temperature_sigma"] = vec_json(rep.temperature_sigma);
    }
    if (f.current_fitted && rep.band != magcal::InterferenceBand::Fine)
      std::cerr << "magcal fit: warning: the current's field reaches " << format_short(rep.current_percent)
                << " % of the Earth field (compassmot: " << magcal::to_string(rep.band)
                << (rep.band == magcal::InterferenceBand::Bad ? "; move the compass away from the power wiring)\n"
                                                              : ")\n");
    const magcal::Autopilot list =
        v.rotations == "px4" || (v.rotations == "auto" && description.format == LogFormat::ULog)
            ? magcal::Autopilot::PX4
            : magcal::Autopilot::ArduPilot;
    x["mount"] = mount_json(b.samples, used, o, list);
  }
  x["ellipsoid"] = ellipsoid_figures(ellipsoid, b.samples, used);
  j["vector"] = x;
  return {};
}

}  // namespace magcal_cli
