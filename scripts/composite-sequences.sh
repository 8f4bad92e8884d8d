#!/usr/bin/env bash
# Builds the labelled cross-video sequences from real pixels (`mroi composite`):
# the SeaDronesSee objects of ../shared/data/seadronessee (North Sea video and nadir
# images), cut out with soft edges, drifting and bobbing in object-free windows of the
# unlabelled Lake Constance 4K frames (another lake, another camera, other light), with
# camera pan and moving water. Nothing here is shipped: the frames stay in ../shared.
#
#   scripts/composite-sequences.sh OUT_DIR [MROI_BINARY [NAMES]]
#
# NAMES, a shell pattern, builds only the sequences it matches (e.g. 'real-[0-9]*').
#
# Three groups, each on its own background frames, so that nothing is trained or tuned
# on what it is validated on:
#   train-*  the trainer learns from these (with the North Sea frames);
#   tune-*   settings (calibration, its variant, defaults) and the trainer's checkpoint
#            are chosen on these (real-tune-* too: the tuning frames' own objects;
#            grey-tune-*: tune-* windows again, objects of the water's own colour;
#            real-trainframe-*: the training frames' own objects, outside the windows
#            that the trainer learns from);
#   val-*    reported only; real-* too (the validation frames' own objects).
# Windows (x, y, w, h in 4K pixels) were picked by eye to hold no object of the frame.
# The objects come from every labelled frame but the North Sea video's last 19, which
# the trainer holds out (`--holdout-last 19`): those are validation frames too.
set -euo pipefail
out=${1:?usage: scripts/composite-sequences.sh OUT_DIR [MROI_BINARY [NAMES]]}
mroi=${2:-target/release/mroi}
names=${3:-*}
shared=${MROI_SHARED:-../shared/data}
objects=$shared/seadronessee
lake=$shared/lake-constance-4k
sequence() { # name background window seed [extra options]
  local name=$1 background=$2 window=$3 seed=$4
  shift 4
  # shellcheck disable=SC2053 # NAMES is a pattern
  [[ $name == $names ]] || return 0
  "$mroi" composite --dataset "$objects" --background "$lake/$background" --window "$window" \
    --seed "$seed" --holdout-last 19 --out "$out/$name" "$@"
}
# Training: eight windows of six other frames, at two scales, more objects.
sequence train-20442-right  20442.jpg 2400,0,1440,2160  31 --objects 18
sequence train-47281-left   47281.jpg 0,0,1320,2160     32 --objects 18 --scale 0.35
sequence train-11493-left   11493.jpg 0,0,1500,2160     33 --objects 18
sequence train-11493-right  11493.jpg 2600,0,1240,2160  34 --objects 18 --scale 0.35 --pan -2,2
sequence train-5042-bottom  5042.jpg  0,1250,3840,910   35 --objects 18 --pan 4,0.5
sequence train-5042-right   5042.jpg  2500,0,1340,2160  36 --objects 18 --wave 2.5
sequence train-27001-bottom 27001.jpg 0,1400,3840,760   37 --objects 18 --pan -3,1
sequence train-34274-left   34274.jpg 0,0,1100,2160     38 --objects 18 --scale 0.35
# Tuning: a near-nadir view, a slightly oblique one and an oblique one.
sequence tune-4-right      4.jpg     2080,320,1760,1840 11
sequence tune-11741-left   11741.jpg 0,0,1600,2160      12
sequence tune-36210-right  36210.jpg 1600,880,2240,1280 22
# More tuning: windows of the five frames that hold boats and swimmers of their own,
# picked by eye to leave them out (3 tuning sequences were too few to tell two models
# apart).
sequence tune-27310-right  27310.jpg 2480,0,1360,2160   39
sequence tune-27310-bottom 27310.jpg 0,1600,3840,560    40 --pan 3,0.5
sequence tune-35222-bottom 35222.jpg 0,1300,3840,860    41 --scale 0.35
sequence tune-36883-mid    36883.jpg 1700,1000,2140,1160 42 --wave 2.5
sequence tune-37124-bottom 37124.jpg 0,900,3840,1260    43 --pan -2,1
sequence tune-44511-left   44511.jpg 0,0,900,2160       44
# Tuning on the frames' own objects: the five oblique tuning frames whole (the
# shore and the sailing boats at the top left out), their boats, swimmers and a floating
# ball boxed by eye in 4K pixels (on full-resolution crops), no object pasted.
sequence real-tune-27310 27310.jpg 0,0,3840,2160  61 --objects 0 --boxes "\
2168,780,186,82,2;957,1053,102,100,2;1231,1145,158,139,2;188,1482,36,34,1;655,1478,40,28,1"
sequence real-tune-35222 35222.jpg 0,80,3840,2080 62 --objects 0 --boxes "\
1005,295,200,85,2;1297,487,313,90,2;2137,357,220,100,2;2458,578,26,24,1;2600,660,40,32,1;\
2490,780,443,200,2"
sequence real-tune-36210 36210.jpg 0,120,3840,2040 63 --objects 0 --boxes "\
1679,261,238,98,2;1323,470,200,110,2;2761,385,306,145,2;2525,628,45,45,1;2745,727,65,43,1;\
878,955,684,360,2"
sequence real-tune-36883 36883.jpg 0,0,3840,2160  64 --objects 0 --boxes "\
793,767,387,390,2;3505,252,245,111,2;3525,700,58,34,1;1358,1858,20,22,5"
sequence real-tune-37124 37124.jpg 0,0,3840,2160  65 --objects 0 --boxes "\
1737,74,262,107,2;1780,543,50,44,1;2267,647,76,66,1;2710,278,275,182,2;3660,275,180,105,2"
# and their far fields at full resolution (as real-852), windows holding only whole objects.
sequence real-tune-27310-far 27310.jpg 100,760,1920,800  66 --scale 1 --objects 0 --boxes "\
957,1053,102,100,2;1231,1145,158,139,2;188,1482,36,34,1;655,1478,40,28,1"
sequence real-tune-35222-far 35222.jpg 1000,280,1960,740 67 --scale 1 --objects 0 --boxes "\
1005,295,200,85,2;1297,487,313,90,2;2137,357,220,100,2;2458,578,26,24,1;2600,660,40,32,1;\
2490,780,443,200,2"
sequence real-tune-36210-far 36210.jpg 1300,150,1920,800 68 --scale 1 --objects 0 --boxes "\
1679,261,238,98,2;1323,470,200,110,2;2761,385,306,145,2;2525,628,45,45,1;2745,727,65,43,1"
sequence real-tune-37124-far 37124.jpg 1700,40,1920,720  69 --scale 1 --objects 0 --boxes "\
1737,74,262,107,2;1780,543,50,44,1;2267,647,76,66,1;2710,278,275,182,2"
# Selection on the training frames' own objects: the six training frames whole, with
# boxes drawn generously by eye on views at a third of the size (reflections included),
# no object pasted. The trainer learns only from windows of these
# frames that hold none of their objects; no training used these clips.
sequence real-trainframe-20442 20442.jpg 0,0,3840,2160 71 --objects 0 --boxes "\
630,1280,350,270,2;1910,1500,170,330,2;1700,885,95,65,1;1635,1075,80,70,1;1885,1085,105,70,1;\
2150,1260,65,60,1;1490,1740,90,70,1"
sequence real-trainframe-47281 47281.jpg 0,0,3840,2160 72 --objects 0 --boxes "\
1415,200,95,125,1;1945,365,115,115,1;2645,755,500,275,2;2045,1045,110,95,1;1920,1270,135,140,1;\
2455,1305,150,115,1;2445,1555,75,110,1;2720,1505,290,465,2"
sequence real-trainframe-11493 11493.jpg 0,0,3840,2160 73 --objects 0 --boxes "\
2195,615,130,220,2;1815,860,230,120,2;1825,975,60,50,1;1670,1030,95,70,1;1975,1135,70,60,1;\
1605,1185,90,60,1;1910,1310,145,90,1;2240,1325,235,135,2"
sequence real-trainframe-5042 5042.jpg 0,0,3840,2160 74 --objects 0 --boxes "\
985,870,195,175,2;2125,590,170,110,2;2150,1020,215,125,2;1455,910,55,50,1;1625,985,55,55,1;\
1760,1110,110,55,1"
sequence real-trainframe-27001 27001.jpg 0,0,3840,2160 75 --objects 0 --boxes "\
185,1120,240,165,2;550,1255,50,45,1;665,1200,65,50,1;1075,1285,65,45,1;1565,955,110,135,2;\
1745,1075,125,170,2;2915,855,215,120,2;2825,5,60,50,2"
sequence real-trainframe-34274 34274.jpg 0,0,3840,2160 76 --objects 0 --boxes "\
3125,125,660,690,2;1125,1335,300,220,1"
# Tuning on objects of the water's own colour: five tuning composites again,
# their objects' brightness only (`--saturation 0`: a white or grey hull, wreckage).
sequence grey-tune-4-right      4.jpg     2080,320,1760,1840 11 --saturation 0
sequence grey-tune-11741-left   11741.jpg 0,0,1600,2160      12 --saturation 0
sequence grey-tune-36210-right  36210.jpg 1600,880,2240,1280 22 --saturation 0
sequence grey-tune-27310-right  27310.jpg 2480,0,1360,2160   39 --saturation 0
sequence grey-tune-37124-bottom 37124.jpg 0,900,3840,1260    43 --pan -2,1 --saturation 0
# Validation: an oblique view with a strong perspective (near field at the bottom), a view
# towards the horizon, and a nadir view with sun glint.
sequence val-852-left      852.jpg   0,0,2560,2160      21
sequence val-16372-right   16372.jpg 2880,560,960,1600  23
sequence val-18218-left    18218.jpg 0,0,1360,2160      24
# Validation on the frames' own objects: the three validation frames with
# their boats and swimmers, no object pasted, boxes drawn by eye in 4K pixels (from views
# at 1280x720 and full-resolution crops); the objects move with the water and the camera.
sequence real-852   852.jpg   1920,0,1920,1080 51 --scale 1 --objects 0 --boxes "\
2685,528,160,66,2;3308,636,98,82,2;3532,480,96,66,2;3013,0,34,26,2;3602,47,42,13,2;3708,100,62,21,2;\
2474,17,14,9,2;2904,432,13,13,1;2951,471,12,12,1;2974,463,14,14,1;2803,494,14,13,1;3082,497,22,16,1;\
3194,471,13,12,1;3265,460,10,10,1;3317,502,12,13,1;3473,500,20,12,1;3246,557,13,12,1;3387,549,13,12,1;\
3426,577,13,12,1"
sequence real-16372 16372.jpg 0,420,3840,1740  52 --objects 0 --boxes "\
75,1040,190,212,2;240,1440,428,362,2;1868,1185,384,182,2;2360,1140,432,210,2;2684,1372,78,46,1;\
2638,1444,54,48,1;60,2106,76,54,1"
sequence real-18218 18218.jpg 0,0,3840,2160    53 --objects 0 --boxes "\
3133,372,326,314,2;1486,72,122,100,1;2104,1018,136,64,1;1774,1318,140,140,1;2272,1326,122,100,1;\
1456,1648,152,94,1"
