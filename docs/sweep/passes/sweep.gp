set terminal pngcairo size 1000,700 font 'DejaVu Sans,11' noenhanced
if (!exists('out')) out = '/tmp/pass5/out/sweep.png'
set output out
set title 'disney_cloud, stage 5, 160x120, kernel auto; reference N=8192 M=512'
set xlabel 'frame time (ms, median)'
set ylabel 'RMS error against the converged reference'
set logscale xy
set grid
set key top right
set datafile separator ','
plot '/tmp/pass5/out/sweep.csv' every ::1 using ($3==0&&$12==1&&$15==0?$4:1/0):9 with points pt 7 ps 1.2 lc rgb '#3060c0' title 'N x M', \
     '/tmp/pass5/out/sweep.csv' every ::1 using ($3==0&&$12==1&&$15==0?$4:1/0):9:(sprintf('%d/%d', int($1), int($2))) with labels offset 0.6,0.6 font ',8' notitle, \
     '/tmp/pass5/out/sweep.csv' every ::1 using ($12>1&&$15==0?$4:1/0):9 with points pt 9 ps 1.3 lc rgb '#a030a0' title 'N x M x K passes', \
     '/tmp/pass5/out/sweep.csv' every ::1 using ($12>1&&$15==0?$4:1/0):9:(sprintf('%d/%d/%d', int($1), int($2), int($12))) with labels offset 0.6,0.6 font ',8' notitle, \
     '/tmp/pass5/out/sweep.csv' every ::1 using ($15==1?$4:1/0):9 with points pt 13 ps 1.3 lc rgb '#c08000' title 'light volume', \
     '/tmp/pass5/out/sweep.csv' every ::1 using ($15==1?$4:1/0):9:(sprintf('%d/%d/%d', int($1), int($2), int($12))) with labels offset 0.6,-0.6 font ',8' notitle, \
     '/tmp/pass5/out/sweep.csv' every ::1 using ($15==2?$4:1/0):9 with points pt 11 ps 1.3 lc rgb '#008080' title 'deep shadow map', \
     '/tmp/pass5/out/sweep.csv' every ::1 using ($15==2?$4:1/0):9:(sprintf('%d/%d', int($1), int($12))) with labels offset 0.6,-0.6 font ',8' notitle, \
     '/tmp/pass5/out/pareto.csv' using 1:2 with lines lw 2 lc rgb '#d04020' title 'Pareto front', \
     '/tmp/pass5/out/sweep.csv' every ::1 using ($3>0?$4:1/0):9 with points pt 5 ps 1.4 lc rgb '#20a040' title 'shadow LOD (64/16)', \
     '/tmp/pass5/out/sweep.csv' every ::1 using ($3>0?$4:1/0):9:(sprintf('lod %g', $3)) with labels offset 0.6,-0.6 font ',8' notitle
