#include "plot_svg.hpp"

#include <magcal/fit/diagnostics.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

namespace magcal_cli {
namespace {

constexpr double kPanel = 380, kGap = 20, kTop = 50;
constexpr double kPi = 3.14159265358979323846;
constexpr int kMaxPoints = 4000;  // per projection: a readable picture, a file of ~0.5 MB at most

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", v);
  return buf;
}

std::string escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '<') out += "&lt;";
    else if (c == '>') out += "&gt;";
    else if (c == '&') out += "&amp;";
    else out += c;
  }
  return out;
}

/// One panel of projections: points (a, b) of `pairs`, each pair its colour, scaled to +-half.
void projections(std::ostringstream& svg, double x0, const std::vector<std::vector<Eigen::Vector2d>>& pairs,
                 const char* const* colours, const char* const* labels, double half, const Eigen::Vector2d& centre,
                 const std::string& title, double circle) {
  const double s = (kPanel / 2 - 10) / half, cx = x0 + kPanel / 2, cy = kTop + kPanel / 2;
  svg << "<rect x='" << num(x0) << "' y='" << num(kTop) << "' width='" << num(kPanel) << "' height='"
      << num(kPanel) << "' fill='none' stroke='#999'/>\n";
  svg << "<line x1='" << num(x0) << "' y1='" << num(cy) << "' x2='" << num(x0 + kPanel) << "' y2='" << num(cy)
      << "' stroke='#ddd'/><line x1='" << num(cx) << "' y1='" << num(kTop) << "' x2='" << num(cx) << "' y2='"
      << num(kTop + kPanel) << "' stroke='#ddd'/>\n";
  if (circle > 0)
    svg << "<circle cx='" << num(cx - centre.x() * s) << "' cy='" << num(cy + centre.y() * s) << "' r='"
        << num(circle * s) << "' fill='none' stroke='#000' stroke-width='1'/>\n";
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    svg << "<g fill='" << colours[p] << "' fill-opacity='0.5'>";
    for (const auto& v : pairs[p])
      svg << "<circle cx='" << num(cx + (v.x() - centre.x()) * s) << "' cy='" << num(cy - (v.y() - centre.y()) * s)
          << "' r='1'/>";
    svg << "</g>\n";
    svg << "<text x='" << num(x0 + 8) << "' y='" << num(kTop + 16 + 14 * double(p)) << "' font-size='12' fill='"
        << colours[p] << "'>" << labels[p] << "</text>\n";
  }
  svg << "<text x='" << num(x0) << "' y='" << num(kTop - 8) << "' font-size='13'>" << escape(title) << "</text>\n";
}

}  // namespace

bool write_plot_svg(const std::string& path, const PlotInput& in, std::string& error) {
  const int d = in.dim;
  const auto& v = *in.values;
  const std::size_t n = v.size() / std::size_t(d);
  const std::size_t stride = std::max<std::size_t>(1, (n + kMaxPoints - 1) / kMaxPoints);
  const Eigen::Matrix3d w = in.correction;
  const auto reading = [&](std::size_t k) {
    Eigen::Vector3d h = Eigen::Vector3d::Zero();
    for (int i = 0; i < d; ++i) h(i) = v[k * std::size_t(d) + std::size_t(i)];
    return h;
  };
  const auto calibrate = [&](const Eigen::Vector3d& h) {
    Eigen::Vector3d m = Eigen::Vector3d::Zero();
    const Eigen::Vector3d c = h - in.hard_iron;
    for (int i = 0; i < d; ++i)
      for (int j = 0; j < d; ++j) m(i) += w(i, j) * c(j);
    return m;
  };
  // Raw: x-y (and x-z), centred on the readings' mid-range, one scale for both.
  std::vector<std::vector<Eigen::Vector2d>> raw(d == 3 ? 2 : 1), cal(d == 3 ? 2 : 1);
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = Eigen::Vector3d::Constant(-1e300);
  for (std::size_t k = 0; k < n; ++k) {
    const Eigen::Vector3d h = reading(k);
    lo = lo.cwiseMin(h);
    hi = hi.cwiseMax(h);
  }
  for (std::size_t k = 0; k < n; k += stride) {
    const Eigen::Vector3d h = reading(k);
    raw[0].emplace_back(h.x(), h.y());
    if (d == 3) raw[1].emplace_back(h.x(), h.z());
    if (in.calibrated) {
      const Eigen::Vector3d m = calibrate(h);
      cal[0].emplace_back(m.x(), m.y());
      if (d == 3) cal[1].emplace_back(m.x(), m.z());
    }
  }
  const Eigen::Vector3d mid = n ? Eigen::Vector3d((lo + hi) / 2) : Eigen::Vector3d::Zero();
  double half = 1e-12;
  for (int i = 0; i < d && n; ++i) half = std::max(half, (hi(i) - lo(i)) / 2);
  // The x-z projection shares the centre's x; its vertical centre is z's (drawn on the same axes
  // as y: the picture is of shapes, the labels say which is which).
  const char* colours[] = {"#1f77b4", "#ff7f0e"};
  const char* raw_labels[] = {"x-y", "x-z"};
  std::ostringstream svg;
  const double width = kGap + 3 * (kPanel + kGap), height = kTop + kPanel + 40;
  svg << "<?xml version='1.0' encoding='UTF-8'?>\n<svg xmlns='http://www.w3.org/2000/svg' width='"
      << num(width) << "' height='" << num(height) << "' viewBox='0 0 " << num(width) << " " << num(height)
      << "' font-family='sans-serif'>\n<rect width='100%' height='100%' fill='#fff'/>\n";
  svg << "<text x='" << num(kGap) << "' y='18' font-size='14'>" << escape(in.title) << "</text>\n";
  if (d == 3) {
    // Centre the x-z points on z's mid-range too: shift them so both projections share mid.
    for (auto& p : raw[1]) p.y() += mid.y() - mid.z();
  }
  projections(svg, kGap, raw, colours, raw_labels, half * 1.05, Eigen::Vector2d(mid.x(), mid.y()),
              "raw readings (" + in.unit + ")", 0);
  if (in.calibrated) {
    const char* cal_labels[] = {"x-y", "x-z"};
    projections(svg, kGap + kPanel + kGap, cal, colours, cal_labels, in.field * 1.3, Eigen::Vector2d::Zero(),
                "calibrated, circle |B| = " + num(in.field) + " " + in.unit, in.field);
    // Cells visited by the calibrated directions.
    const int cells = d == 3 ? 72 : 36;
    std::vector<int> count(std::size_t(cells), 0);
    for (std::size_t k = 0; k < n; ++k) {
      const Eigen::Vector3d m = calibrate(reading(k));
      const double r = std::sqrt(m.x() * m.x() + m.y() * m.y() + (d == 3 ? m.z() * m.z() : 0.0));
      if (!(r > 0) || !std::isfinite(r)) continue;
      const Eigen::Vector3d u = m / r;
      // diagnostics.hpp's cells, so the picture counts what the JSON's cells_visited counts.
      const int c = d == 3 ? magcal::detail::cell_of<double, 3>(u)
                           : magcal::detail::cell_of<double, 2>(Eigen::Vector2d(u.head<2>()));
      ++count[std::size_t(c)];
    }
    const int peak = std::max(1, *std::max_element(count.begin(), count.end()));
    int visited = 0;
    for (int c : count) visited += c > 0 ? 1 : 0;
    const double x0 = kGap + 2 * (kPanel + kGap);
    const auto shade = [&](int c) {
      if (c == 0) return std::string("#f4f4f4");
      const int level = 230 - int(180.0 * std::sqrt(double(c) / double(peak)));
      char buf[16];
      std::snprintf(buf, sizeof buf, "#%02x%02xff", level, level);
      return std::string(buf);
    };
    if (d == 3) {
      const double cw = kPanel / 12, ch = kPanel / 6;
      for (int band = 0; band < 6; ++band)
        for (int s = 0; s < 12; ++s)
          svg << "<rect x='" << num(x0 + s * cw) << "' y='" << num(kTop + (5 - band) * ch) << "' width='"
              << num(cw) << "' height='" << num(ch) << "' fill='" << shade(count[std::size_t(band * 12 + s)])
              << "' stroke='#bbb'/>\n";
      svg << "<text x='" << num(x0) << "' y='" << num(kTop + kPanel + 16)
          << "' font-size='11'>longitude -180 .. 180 deg (12 sectors); rows: z from -1 (bottom) to +1</text>\n";
    } else {
      const double cx = x0 + kPanel / 2, cy = kTop + kPanel / 2, ro = kPanel / 2 - 10, ri = ro * 0.55;
      for (int s = 0; s < 36; ++s) {
        const double a0 = -kPi + 2 * kPi * s / 36, a1 = a0 + 2 * kPi / 36;
        const auto pt = [&](double r, double a) { return num(cx + r * std::cos(a)) + "," + num(cy - r * std::sin(a)); };
        svg << "<polygon points='" << pt(ri, a0) << " " << pt(ro, a0) << " " << pt(ro, a1) << " " << pt(ri, a1)
            << "' fill='" << shade(count[std::size_t(s)]) << "' stroke='#bbb'/>\n";
      }
    }
    svg << "<text x='" << num(x0) << "' y='" << num(kTop - 8) << "' font-size='13'>cells visited: " << visited
        << " of " << cells << "</text>\n";
  } else {
    svg << "<text x='" << num(kGap + kPanel + kGap) << "' y='" << num(kTop + 20)
        << "' font-size='13'>no calibration (the fit is not Ok: see the JSON's reason)</text>\n";
  }
  svg << "</svg>\n";
  std::ofstream out(path, std::ios::binary);
  if (!(out << svg.str())) {
    error = "cannot write '" + path + "'";
    return false;
  }
  return true;
}

}  // namespace magcal_cli
