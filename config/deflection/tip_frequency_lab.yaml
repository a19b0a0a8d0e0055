# The tip's eigenfrequency against the telescope extension, w(x_t) = c2 x_t^2 + c1 x_t
# + c0 rad/s (Paper F Eq. 54), identified by `crane deflection identify`
# (runtime/experiments/deflection.py) from payload impulses on the emulator; loaded
# by the tip_frequency block (the band-pass centre, Eq. 58). The seed's curve on its
# crane: 0.11 x_t^2 - 1.716 x_t + 11.63. valve: the main valve's small openings
# (identify_valve), from which a plant's own dynamic-compensator gain and threshold
# follow (config/controllers/deflection_static_dynamic_lab.yaml says how).
plant: lab
payload_kg: 581.0
fit:
  c2: 0.20963915029161728
  c1: -2.5371229414898955
  c0: 13.70260793838669
  x_min: 1.5
  x_max: 4.5
rms_residual: 0.9560031214801159
seed_curve:
  c2: 0.11
  c1: -1.716
  c0: 11.63
points:
- x_t: 1.5
  main: 1.3
  knuckle: 1.7
  omega_d: 11.847709383937303
  sigma: 0.7247460091557425
  zeta: 0.06105769330764563
  omega_n: 11.869855703588954
  amplitude: 0.014300803310183623
- x_t: 1.5
  main: 1.4
  knuckle: 1.8
  omega_d: 9.27603403407494
  sigma: 0.5348680083659644
  zeta: 0.05756566294434504
  omega_n: 9.291441825017792
  amplitude: 0.02110413599176892
- x_t: 1.5
  main: 1.5
  knuckle: 1.9
  omega_d: 10.046139094593954
  sigma: 0.6129170855383329
  zeta: 0.06089698145077887
  omega_n: 10.064818829053698
  amplitude: 0.017890749726404004
- x_t: 2.0
  main: 1.3
  knuckle: 1.7
  omega_d: 10.845162277835374
  sigma: 0.6333204557921568
  zeta: 0.058297269436254656
  omega_n: 10.863638415940958
  amplitude: 0.017307658145960494
- x_t: 2.0
  main: 1.4
  knuckle: 1.8
  omega_d: 8.37392911592273
  sigma: 0.44981476335375176
  zeta: 0.05363876457090964
  omega_n: 8.386001559732112
  amplitude: 0.023842812496013544
- x_t: 2.0
  main: 1.5
  knuckle: 1.9
  omega_d: 9.118350392466423
  sigma: 0.5154976390072674
  zeta: 0.056443961292437166
  omega_n: 9.132910362836956
  amplitude: 0.020277464412166376
- x_t: 2.5
  main: 1.3
  knuckle: 1.7
  omega_d: 9.970671104671785
  sigma: 0.5378895616033479
  zeta: 0.05386884702442083
  omega_n: 9.985169375529827
  amplitude: 0.018237936703952597
- x_t: 2.5
  main: 1.4
  knuckle: 1.8
  omega_d: 7.626318526837321
  sigma: 0.38933726852572365
  zeta: 0.05098539939243394
  omega_n: 7.6362502435059865
  amplitude: 0.026554598946561023
- x_t: 2.5
  main: 1.5
  knuckle: 1.9
  omega_d: 8.34278295059208
  sigma: 0.44110474398249616
  zeta: 0.05279886570066168
  omega_n: 8.35443599268399
  amplitude: 0.02260682451075683
- x_t: 3.0
  main: 1.3
  knuckle: 1.7
  omega_d: 9.24625060397716
  sigma: 0.4762101494444846
  zeta: 0.05143488257473619
  omega_n: 9.258505621210258
  amplitude: 0.01993245018671242
- x_t: 3.0
  main: 1.4
  knuckle: 1.8
  omega_d: 7.000985409499622
  sigma: 0.3409743767323606
  zeta: 0.048646107583078246
  omega_n: 7.009283859968479
  amplitude: 0.029256435050920845
- x_t: 3.0
  main: 1.5
  knuckle: 1.9
  omega_d: 7.6963005583432835
  sigma: 0.3993090101302742
  zeta: 0.051813549332236426
  omega_n: 7.706652319258107
  amplitude: 0.02554054382761325
- x_t: 3.5
  main: 1.3
  knuckle: 1.7
  omega_d: 8.631395948612845
  sigma: 0.411638596533581
  zeta: 0.047636706400334974
  omega_n: 8.641206070675919
  amplitude: 0.02110244781694662
- x_t: 3.5
  main: 1.4
  knuckle: 1.8
  omega_d: 6.468892313821767
  sigma: 0.3046433748806606
  zeta: 0.04704145640128742
  omega_n: 6.476061716327371
  amplitude: 0.031980424297717934
- x_t: 3.5
  main: 1.5
  knuckle: 1.9
  omega_d: 7.137903152549447
  sigma: 0.3419965327861459
  zeta: 0.047857844399611646
  omega_n: 7.1460914522284895
  amplitude: 0.02710852683553833
- x_t: 4.0
  main: 1.3
  knuckle: 1.7
  omega_d: 8.10833386578792
  sigma: 0.3598569287209722
  zeta: 0.04433747489855087
  omega_n: 8.116315364020286
  amplitude: 0.022230613496303404
- x_t: 4.0
  main: 1.4
  knuckle: 1.8
  omega_d: 6.01121477525203
  sigma: 0.2746042797824874
  zeta: 0.04563440327523153
  omega_n: 6.017483741954204
  amplitude: 0.03463525380604846
- x_t: 4.0
  main: 1.5
  knuckle: 1.9
  omega_d: 6.6586910079453165
  sigma: 0.3049696719961134
  zeta: 0.04575228258501608
  omega_n: 6.665671192020293
  amplitude: 0.029356407739599417
- x_t: 4.5
  main: 1.3
  knuckle: 1.7
  omega_d: 7.664805196978537
  sigma: 0.3240925271653441
  zeta: 0.042245456889354376
  omega_n: 7.67165397250121
  amplitude: 0.02347103054957528
- x_t: 4.5
  main: 1.4
  knuckle: 1.8
  omega_d: 5.615411326819799
  sigma: 0.2493287433858405
  zeta: 0.044357095943505696
  omega_n: 5.620943799012267
  amplitude: 0.03721852063482568
- x_t: 4.5
  main: 1.5
  knuckle: 1.9
  omega_d: 6.252961912977054
  sigma: 0.26888857454780374
  zeta: 0.04296208969801189
  omega_n: 6.258740588222523
  amplitude: 0.030934653066655642
valve:
  plant: lab
  axis: main
  out:
    gain: 0.6350204153777812
    threshold: 0.021690862510837336
    points:
    - - 0.02
      - 0.0011205161289100948
    - - 0.03
      - 0.006595612903099627
    - - 0.04
      - 0.012137806451539713
    - - 0.06
      - 0.02320206451600215
    - - 0.08
      - 0.034917161290233714
    - - 0.1
      - 0.049342967741840806
    - - 0.12
      - 0.06421832258052414
  in:
    gain: 0.3150281312567208
    threshold: 0.03173120581156918
    points:
    - - 0.02
      - -0.0011688142379830612
    - - 0.03
      - 0.0010339510567587424
    - - 0.04
      - 0.0034941824249723444
    - - 0.06
      - 0.00861080978869831
    - - 0.08
      - 0.013976729699759013
    - - 0.1
      - 0.021292035595119656
    - - 0.12
      - 0.02865638264743375
  gain: 0.475024273317251
  threshold: 0.026711034161203257
