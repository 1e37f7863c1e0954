# magcal benchmark figures (gnuplot 5, pngcairo). magcal_bench calls this itself; by hand:
#   gnuplot -e "dir='bench-results'" bench/plots.gp
# Reads the CSV/DAT files magcal_bench wrote into `dir` and writes four PNGs there:
#   fig3.png            the paper's Figure 3: true circle, distorted noisy 2-D samples, the
#                       true and the two-step-estimated ellipse, the calibrated samples
#   ratio_vs_noise.png  hard-iron RMSE / CRLB against noise, one panel per coverage
#   divergence.png      EKF divergence rate against the initial-guess error (two-step for reference)
#   models.png          axis, full and auto on the random-pole grid (models.csv), per truth
if (!exists("dir")) dir = "bench-results"
set terminal pngcairo size 900,800 enhanced font "sans,10"
set datafile separator ","
set datafile columnheaders

# ---- Figure 3 (2-D).
set output dir."/fig3.png"
set title "2-D calibration (Gebre-Egziabher et al., Fig. 3 style): 2% noise, 360 deg swing"
set size ratio -1
set xlabel "x [G]"
set ylabel "y [G]"
set key top left
plot dir."/fig3_samples.csv" using 1:2 with points pt 7 ps 0.4 lc rgb "#999999" title "raw samples", \
     dir."/fig3_curves.csv" using 4:5 with lines lw 2 lc rgb "#1f77b4" title "true ellipse", \
     dir."/fig3_curves.csv" using 6:7 with lines lw 2 dt 2 lc rgb "#d62728" title "two-step estimate", \
     dir."/fig3_samples.csv" using 3:4 with points pt 7 ps 0.3 lc rgb "#2ca02c" title "calibrated samples", \
     dir."/fig3_curves.csv" using 2:3 with lines lw 2 lc rgb "black" title "true circle (R = 0.5 G)"
set size noratio
set size 1,1

# ---- RMSE / CRLB against noise, per coverage (hard iron 0.1 F).
set output dir."/ratio_vs_noise.png"
set datafile separator whitespace
set datafile nocolumnheaders
unset key
set multiplot layout 3,2 title "Hard-iron RMSE / Cramer-Rao bound vs noise (hard iron 0.1 F; 1 = efficient)"
set logscale x
set logscale y
set xlabel "noise [% of F]"
set ylabel "RMSE / CRLB"
set xrange [0.07:3]
set yrange [0.1:20]
names = "sphere cap90 cap45 arc360 arc120"
do for [i=0:4] {
  set title word(names, i+1)
  if (i == 0) { set key top left } else { unset key }
  plot dir."/ratio_vs_noise.dat" index i using 1:2 with linespoints lw 2 pt 7 title "two-step", \
       "" index i using 1:3 with linespoints lw 2 pt 5 title "EKF zero guess", \
       "" index i using 1:4 with linespoints lw 2 pt 9 title "EKF good guess", \
       "" index i using 1:5 with linespoints lw 2 pt 11 title "refined (ML)", \
       1 with lines lc rgb "black" dt 2 notitle
}
unset multiplot
unset logscale
set xrange [*:*]
set yrange [*:*]

# ---- EKF divergence against initial-guess error.
set output dir."/divergence.png"
set datafile separator ","
set datafile columnheaders
set multiplot layout 2,1 title "Divergence (error > 10 CRLB or failure) vs initial hard-iron guess error, noise 0.5% F"
set xlabel "initial hard-iron error [F]"
set ylabel "divergence rate"
set yrange [-0.02:1.02]
set key top left
set title "3-D, full sphere"
plot dir."/divergence.csv" using ($1==3 ? $2 : 1/0):5 with linespoints lw 2 pt 7 title "EKF (s0 = 1)", \
     "" using ($1==3 ? $2 : 1/0):6 with linespoints lw 2 pt 5 title "two-step (no guess)"
set title "2-D, 360 deg swing"
plot dir."/divergence.csv" using ($1==2 ? $2 : 1/0):5 with linespoints lw 2 pt 7 title "EKF (s0 = 1)", \
     "" using ($1==2 ? $2 : 1/0):6 with linespoints lw 2 pt 5 title "two-step (no guess)"
unset multiplot

# ---- Models on the random-pole grid: axis, full and auto (models.csv), per truth.
set output dir."/models.png"
set datafile separator ","
set datafile columnheaders
set multiplot layout 2,1 title "Hard-iron RMSE / CRLB of the truth's model (random-pole grid: 3-D caps about random poles,\n2-D arcs from random starts; 300 samples per trial)"
set logscale y
set yrange [0.5:1000]
set xrange [-0.5:11.5]
set ylabel "RMSE / CRLB"
set xlabel "coverage / noise (% of F)"
set xtics rotate by -30 font "sans,8"
set key top left
set grid ytics
cell(t) = strcol(1) eq t ? int($0 / 2) : NaN
# The cells of bench/models.cpp, in its order (each twice in the CSV: axis, then soft truth).
cells = "cap180/0.5%% cap180/2%% cap90/0.5%% cap90/2%% cap45/0.5%% cap45/2%% arc360/0.5%% arc360/2%% arc180/0.5%% arc180/2%% arc120/0.5%% arc120/2%%"
set xtics ()
do for [i=1:words(cells)] { set xtics add (word(cells, i) i - 1) }
do for [t in "axis soft"] {
  set title (t eq "axis" ? "axis-aligned truths (scale factors 0.85-1.15)" : "soft-iron truths (off-diagonal up to 0.1, eigenvalues 0.8-1.2)")
  plot dir."/models.csv" using (cell(t) - 0.15):8 with points pt 7 ps 1.3 title "axis (refined)", \
       "" using (cell(t)):9 with points pt 5 ps 1.3 title "full (refined)", \
       "" using (cell(t) + 0.15):10 with points pt 9 ps 1.5 title "auto", \
       1 with lines lc rgb "black" dt 2 notitle
}
unset multiplot
unset logscale
unset grid
set xtics autofreq
