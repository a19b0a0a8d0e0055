# The tip's eigenfrequency against the telescope extension, w(x_t) = c2 x_t^2 + c1 x_t
# + c0 rad/s (Paper F Eq. 54), identified by `crane deflection identify`
# (runtime/experiments/deflection.py) from payload impulses on the emulator; loaded
# by the tip_frequency block (the band-pass centre, Eq. 58). The seed's curve on its
# crane: 0.11 x_t^2 - 1.716 x_t + 11.63. valve: the main valve's small openings
# (identify_valve), from which a plant's own dynamic-compensator gain and threshold
# follow (config/controllers/deflection_static_dynamic_lab.yaml says how).
plant: nominal
payload_kg: 581.0
fit:
  c2: 0.20712563548989782
  c1: -2.5044250660243588
  c0: 13.558352023283234
  x_min: 1.5
  x_max: 4.5
rms_residual: 0.946562535731316
seed_curve:
  c2: 0.11
  c1: -1.716
  c0: 11.63
points:
- x_t: 1.5
  main: 1.3
  knuckle: 1.7
  omega_d: 11.73827545432722
  sigma: 0.6877517639714636
  zeta: 0.05849022055507764
  omega_n: 11.75840606249447
  amplitude: 0.014420063490337103
- x_t: 1.5
  main: 1.4
  knuckle: 1.8
  omega_d: 9.186824934874176
  sigma: 0.5088620018360629
  zeta: 0.055305633664511154
  omega_n: 9.200907179237193
  amplitude: 0.021303331604727596
- x_t: 1.5
  main: 1.5
  knuckle: 1.9
  omega_d: 9.950097715440588
  sigma: 0.5847583456177456
  zeta: 0.05866787936517505
  omega_n: 9.967265766978706
  amplitude: 0.01814487196599629
- x_t: 2.0
  main: 1.3
  knuckle: 1.7
  omega_d: 10.723405362048116
  sigma: 0.5904348713666155
  zeta: 0.05497711654335588
  omega_n: 10.739647847863914
  amplitude: 0.016470344778180254
- x_t: 2.0
  main: 1.4
  knuckle: 1.8
  omega_d: 8.297056611869172
  sigma: 0.42936961825269365
  zeta: 0.0516804765065539
  omega_n: 8.308159043352529
  amplitude: 0.02406822537358874
- x_t: 2.0
  main: 1.5
  knuckle: 1.9
  omega_d: 9.035099089028211
  sigma: 0.49192373395417044
  zeta: 0.05436533995778256
  omega_n: 9.048480784561894
  amplitude: 0.020527354863138152
- x_t: 2.5
  main: 1.3
  knuckle: 1.7
  omega_d: 9.876155975848812
  sigma: 0.5099862853822066
  zeta: 0.05156942690363674
  omega_n: 9.889314580423264
  amplitude: 0.018174461245378543
- x_t: 2.5
  main: 1.4
  knuckle: 1.8
  omega_d: 7.558406138750319
  sigma: 0.3720909912697498
  zeta: 0.04916921986062298
  omega_n: 7.5675593862276775
  amplitude: 0.02681652491975749
- x_t: 2.5
  main: 1.5
  knuckle: 1.9
  omega_d: 8.275696817717627
  sigma: 0.42618654976255693
  zeta: 0.051430415532315685
  omega_n: 8.286663550185935
  amplitude: 0.023045110648740475
- x_t: 3.0
  main: 1.3
  knuckle: 1.7
  omega_d: 9.165876940182388
  sigma: 0.4482463547536339
  zeta: 0.04884544141026942
  omega_n: 9.1768308732981
  amplitude: 0.019795396888767525
- x_t: 3.0
  main: 1.4
  knuckle: 1.8
  omega_d: 6.940481245589165
  sigma: 0.3266563296484524
  zeta: 0.0470133297409323
  omega_n: 6.948164094066455
  amplitude: 0.029573821087500663
- x_t: 3.0
  main: 1.5
  knuckle: 1.9
  omega_d: 7.630423355079853
  sigma: 0.37159418085427826
  zeta: 0.048641380737196684
  omega_n: 7.639466134030103
  amplitude: 0.025277052980445375
- x_t: 3.5
  main: 1.3
  knuckle: 1.7
  omega_d: 8.563299444438583
  sigma: 0.39232316543315787
  zeta: 0.045766480349171516
  omega_n: 8.572281775656796
  amplitude: 0.02118898078626482
- x_t: 3.5
  main: 1.4
  knuckle: 1.8
  omega_d: 6.413878150472205
  sigma: 0.29226971943880914
  zeta: 0.045521093368319235
  omega_n: 6.420533818772828
  amplitude: 0.032346081448098404
- x_t: 3.5
  main: 1.5
  knuckle: 1.9
  omega_d: 7.082264992862997
  sigma: 0.3257507376608597
  zeta: 0.045946700701776755
  omega_n: 7.089752532509107
  amplitude: 0.027330004643824832
- x_t: 4.0
  main: 1.3
  knuckle: 1.7
  omega_d: 8.046693854235867
  sigma: 0.3438445591161454
  zeta: 0.04269220039444034
  omega_n: 8.054036942095005
  amplitude: 0.022508697038850313
- x_t: 4.0
  main: 1.4
  knuckle: 1.8
  omega_d: 5.9608575793895175
  sigma: 0.263030997226635
  zeta: 0.04408347095593487
  omega_n: 5.966658058517138
  amplitude: 0.03501405982783246
- x_t: 4.0
  main: 1.5
  knuckle: 1.9
  omega_d: 6.61237207287087
  sigma: 0.2924660559671648
  zeta: 0.044186926495843847
  omega_n: 6.618836818050101
  amplitude: 0.029530976323606118
- x_t: 4.5
  main: 1.3
  knuckle: 1.7
  omega_d: 7.608024772258661
  sigma: 0.30932417083141817
  zeta: 0.04062405600610191
  omega_n: 7.614310367850919
  amplitude: 0.023808670962331795
- x_t: 4.5
  main: 1.4
  knuckle: 1.8
  omega_d: 5.5701518381354305
  sigma: 0.2387767913885919
  zeta: 0.042827864036656206
  omega_n: 5.575267334934653
  amplitude: 0.037621901303740914
- x_t: 4.5
  main: 1.5
  knuckle: 1.9
  omega_d: 6.207654436872092
  sigma: 0.2581464138241032
  zeta: 0.04154926723910935
  omega_n: 6.213019650587628
  amplitude: 0.03129499590509672
valve:
  plant: nominal
  axis: main
  out:
    gain: 1.2080110095780343
    threshold: 0.006400991436355251
    points:
    - - 0.02
      - 0.018183225806513922
    - - 0.03
      - 0.027952516128887
    - - 0.04
      - 0.03790296774180346
    - - 0.06
      - 0.06501677419343437
    - - 0.08
      - 0.09045316129026021
    - - 0.1
      - 0.11363509677408978
    - - 0.12
      - 0.136333935483804
  in:
    gain: 0.692682827494777
    threshold: 0.029883537486175404
    points:
    - - 0.02
      - 0.002648222469458953
    - - 0.03
      - 0.006314048943296795
    - - 0.04
      - 0.009673368186929803
    - - 0.06
      - 0.016845637374877705
    - - 0.08
      - 0.02607763515018727
    - - 0.1
      - 0.039175710789781264
    - - 0.12
      - 0.07556833592886032
  gain: 0.9503469185364057
  threshold: 0.018142264461265326
