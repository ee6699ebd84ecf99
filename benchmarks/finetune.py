"""Plain RL fine-tuning on the robustness conditions, with and without knowing the wind.

    OMP_NUM_THREADS=1 python benchmarks/finetune.py                        # inputs none, history, oracle; 1M steps
    OMP_NUM_THREADS=1 python benchmarks/finetune.py --inputs history --steps 200000 --seed 1

Chapter 6's self-play recipe keeps its learner near the start (cross-entropy
toward the expert's labels, KL to the champion, a gate) and misses the
robustness bar. This benchmark asks what the same budget of plain RL buys with
no anchor at all: Double DQN fine-tuning of the expert's Q-network, episodes
drawn from self-play's training distribution of conditions
(:func:`lunarlab.selfplay.draw_condition`). And whether it would help to know
the wind, which the 8 numbers of an observation do not show. The network's
first layer is widened by inputs whose weights start at zero, so every run
starts as the expert, exactly:

* ``none``: the observation alone;
* ``history``: + the observation's change since the last step and the last
  action (one-hot), from which a pilot could estimate the wind;
* ``oracle``: + the wind force and turbulence torque the next step applies
  (scaled by 1/10 and 1): an upper bound on what estimating the wind can buy.

Every ``--every`` steps the greedy network flies the development seeds
(``dev_seeds(100)``, the rows of ``benchmarks/selfplay.py``) under the six
conditions of the robustness suite and under nominal physics. One row per
checkpoint:

* failures (crashed + hovered) per condition and summed;
* every test of chapter 6's bar (:func:`lunarlab.verdicts.robustness_bar`:
  the suite's paired difference to the start, chapter 5's DAgger student, and
  to the expert, with bootstrap 95% CIs; the failures; the nominal difference
  to the start and its failures), and whether all of them hold;
* the share of the suite's paired flights it wins against the start;
* chapter 6's gate against the start: the share of the gate's 240 paired
  flights (its seeds under each kind of training condition, as
  :func:`lunarlab.gate.gate_flights` flies them) that it wins, the shares won
  and lost by more than a near tie, and whether it reaches the gate's 55%.

Then one row per input: the median failures over the second half's
checkpoints (a single checkpoint's count swings a lot), the best checkpoint,
and the checkpoints that meet the whole bar and that the gate would accept.

Where it stands (25 December): the best recipe found here is ``--kinds 0.1
0.3 0.1 0.5 --average 1e-4 --decay``, 400,000 steps (about 5 minutes a run),
scored with the one-flag stand-still rule (``--still``). Its last checkpoints
on training seeds 0 to 3 lose 60, 62, 74 and 82 suite flights on
``dev_seeds(100)`` (the bar allows 67) and 86, 78, 76 and 94 on fresh
development seeds (it allows 70), and the gate refuses all four (24-35% of
its flights won against the start, where it asks 55%). Each change listed
below moved those counts by less than the swing from one training seed to
the next, or traded the gate's share against the failures. Of the flights
the bar allows, 39 of 67 (43 of 70 on the fresh seeds) are lost by every
pilot tried, nearly all of them pushed by 3. The mean of the four runs,
over twice the issue's budget, loses 62 and 72, and with the margin below
meets every test on both sets of seeds, at the edge of two; the mean of four
runs on training seeds 4 to 7 loses 81 and 89, and those runs lose 67-165
each: seeds 0 to 3, on which every change below was tried, are the
recipe's good ones. The mean of all eight runs, about 35 minutes of
training, loses 67 and 80 (64 and 79 with the margin): more runs of the
recipe do not reach the bar on the fresh seeds. An anchor to the expert's
weights, chapter 6's safety cost in the training reward, or a later first
gradient step each bring the bad runs back to about 80 flights lost and
take the good ones up to it (64-86 over 14 runs): a re-roll of each run, as
far as these few seeds tell, and none of them a recipe that meets the bar
(one of the eight anchored runs loses 67 or fewer, against three of the
eight without).

``--crash-cost C`` makes a crash cost ``C`` more points in training (the bar
counts failures, a return only pays -100 for one). With ``C = 100``
(observation only, seeds 0 and 1, 400,000 steps) the 8 checkpoints had 86 to
120 suite failures, against 75 to 98 at the same checkpoints without it: no
help.

``--average R`` checkpoints a moving average of the online network's weights
instead of the network itself (each gradient step moves it a share ``R`` of
the way; ``R = 1e-4`` averages over about 10,000 gradient steps, 40,000 env
steps). Training itself is unchanged, so the two are paired checkpoint by
checkpoint. At ``R = 1e-4`` (observation only, seeds 0 and 1, 800,000 steps,
16-17 minutes a run) the average had fewer suite failures than the network at
7 of the first 8 checkpoints and as many at the eighth (82.5 against 87.6 on
average over 400,000 steps), and the gate accepted 8 of its 16 checkpoints
(the network's, over 400,000 steps: none of 8). Three of them (seed 1 at
400k, 500k and 800k) met every test of the bar but the failures (83, 74, 83;
72 to 105 over the 16). After 400,000 steps both runs lost more flights
again, under gravity -11.5 too.

``--decay`` takes the step size linearly from ``lr`` to 0 over the run, so the
learner stops drifting where the plain runs did. With ``--average 1e-4
--decay`` (observation only, 400,000 steps, 5.0-5.1 minutes a run on 20
December) the last checkpoints of training seeds 0 to 3 lost 89, 66, 78 and
134 suite flights (83-89, 66-77, 78-104 and 134-144 over their 4
checkpoints). Seed 1's last one met every test of the bar (suite +22.2
against the start, +53.4 against the expert, nominal +0.1, 66 failures
against at most 67) and the gate refused it (0.296 of the gate's flights
won); seed 3's lost more flights than the expert. Against the average alone
at 400,000 steps (73 and 83 for seeds 0 and 1) that is no help, and the
training seed moves the count more than any recipe here did.

``--kinds W W W W`` weights the kinds of training condition an episode is
drawn from (nominal, wind, gravity, push; by default all alike). Each row
also splits the suite's failures into crashes and hovers, and counts the
hovers that stood on a wrong leg flag (:func:`hovered_on_a_wrong_flag`;
chapter 1 shows how Gymnasium's flag reads 0 for a foot on a seam of the
ground). Measured on 22 December, observation only, ``--average 1e-4 --decay``,
400,000 steps, 4.9-5.1 minutes a run, two at a time:

* ``--kinds 0.1 0.3 0.1 0.5``: the last checkpoints of seeds 0 to 3 lost 88,
  70, 93 and 88 suite flights (70-100 over the 16 checkpoints), against 89,
  66, 78 and 134 with the kinds alike: a narrower spread, no lower count.
  They crashed 57-70 times and hovered 13-28 (2-17 of those on a wrong
  flag); the gate refused all 16 checkpoints (0.10-0.44 of its flights won).
* With the kinds alike (a scratch run that reproduced the rows above), seed
  1's last checkpoint crashed 59 times and hovered 7, seed 3's crashed 116
  and hovered 18. Seed 3's pushed flights leave the screen (54 of its 56
  crashes under push 3 end off screen, a median of 54 steps in); seed 1
  lands 24 of those flights.
* So hovers are a fifth to a third of what these learners lose. Of the 71
  hovers of four of those last checkpoints (seeds 1 and 3 with the kinds
  alike, 0 and 3 weighted), 67 stood on both feet for their last 100 steps
  (the physics asked) while the learner kept firing a side engine, which
  keeps the lander awake, so the +100 for coming to rest is never paid. Three
  scratch changes aimed at them, each on two training seeds and 400,000
  steps, missed the bar: an extra cost of 1 point for an engine fired with
  both feet on the ground (the physics asked, as in :mod:`lunarlab.contacts`)
  took the kinds-weighted seeds 0 and 3 from 88 and 88 to 70 and 84 (hovers
  28 and 18 to 13 and 13; several of the rest hop on the main engine
  instead); advantage learning (the TD target minus 0.5 times the target
  network's gap to its best action), kinds alike, gave seeds 1 and 3 88 and
  103 against 66 and 134; temporally extended exploration (epsilon 0.02,
  each random action held for a Zipf(2) number of steps up to 100) gave
  seeds 0 and 3 85 and 94 against 88 and 88 with the same kinds.
* Two changes that need no more training, tried on those checkpoints on 22
  December (scratch): averaging the Q-values of the four weighted seeds' last
  checkpoints lost 67 suite flights (14 in wind, against 23-36 for the four
  alone; 53 pushed, against 47-60), a majority vote of the same four 80, each
  seed's four checkpoints averaged 73, 74, 73 and 85, all sixteen 78. Four
  training runs are four times the issue's budget, and the one ensemble at 67
  is within one training seed's swing. Doing nothing whenever both leg flags
  read 1 (chapter 6 tries it on the expert) gave the weighted seeds 94, 74, 88
  and 100 and the kinds-alike seeds 1 and 3 74 and 142: fewer hovers, more
  crashes, as for the expert.
* A longer run inside the issue's 8 minutes, ``--steps 600000 --every 200000``
  with the same kinds (6.7 minutes a run, two at a time): the last checkpoints
  of seeds 0 to 3 lost 98, 103, 99 and 68 suite flights (68-118 over the 12
  checkpoints), against 88, 70, 93 and 88 at 400,000 steps: no better on the
  whole, and the seeds ranked differently. Seed 3's last one met every test of
  the bar but the failures (suite +20.5 [+10.9, +29.8] against the start,
  +51.7 against the expert, nominal -2.3, 68 failures against at most 67) and
  the gate refused it (0.20); the gate accepted seed 2's last two (0.637 and
  0.642 of its flights won), which lost 87 and 99.
* Chapter 6's stand-still rule, applied to the last checkpoints of the
  kinds-weighted runs at 400,000 steps (scratch, 23 December; the runs
  reproduced 88, 70, 93 and 88 suite failures): doing nothing once both leg
  flags read 1 and the lander moves slower than 0.5 units/s and turns slower
  than 0.25 rad/s gave 85, 59, 74 and 77 (hovers 28, 13, 23, 18 down to 25, 2,
  4, 5); with at least one flag instead of both, 60, 62, 74 and 82. Seed 0's
  hovers are mostly a lander standing still on the pad on one flag (a foot on
  a seam of the ground, chapter 1) while it fires its two side engines in
  turn, which only the one-flag rule catches. The two rules take the expert's
  135 to 125 and 126 and the start's 110 to 100 and 102. Two of the four seeds
  then lose at most 67 (the bar asks it of all three), and what the rule
  leaves is crashes: 45-59 pushed and 10-14 in wind 15, against 46 pushed
  flights that no change saved for the expert (``benchmarks/rescue.py``).
* Harder shoves in training do not buy fewer pushed crashes (scratch, 23
  December, kinds weighted, seeds 0 and 1, 400,000 steps): with the push kind
  drawn from 1.5 to 3 instead of 0.5 to 3, the last checkpoints lost 95 and 77
  suite flights (88 and 70 before), 97 and 80 with the one-flag stand-still
  rule; push 3 still crashed 33 and 34 times (36 and 34 before), and wind 15
  crashed 27 and 16 times (13 and 10).
* Nor does choosing the checkpoint on other flights, or the stand-still rule
  in training (scratch, 23 December, kinds weighted, 400,000 steps, one
  checkpoint every 100,000). With the one-flag stand-still rule at
  evaluation, seeds 0 to 3 lost 59-78, 60-79, 74-87 and 76-87 suite flights
  over their four checkpoints (the last ones 60, 62, 74 and 82, as above);
  taking each seed's checkpoint with the fewest failures on 360 validation
  flights (the gate's 60 seeds under the suite's six conditions) picks ones
  that lose 59, 60, 78 and 76; the mean of each seed's four checkpoints'
  Q-values, with the same rule, 59, 70, 69 and 84. Seeds 2 and 3 lose more
  than 67 at every checkpoint: 12-22 pushed by 2 and 34-47 by 3, against
  11-17 and 33-37 for seeds 0 and 1. With the rule inside training as well (the learner does
  nothing whenever it holds, so it never flies those states), seeds 0 and 1
  lost 71-92 and 79-90 (92 and 83 at the last checkpoints): no hovers left,
  but wind 15 crashed 15-24 times (5-14 without) and gravity -11.5 up to 13.
* Three changes aimed at the seeds that stay above 67 (scratch, 24 December,
  kinds weighted, 400,000 steps, seeds 2 and 3, scored with the one-flag
  stand-still rule; without a change their four checkpoints lost 87, 77, 78,
  74 and 76, 87, 87, 82, which the scratch loop reproduced), each worse or no
  better: replaying failures (the last 100 transitions of every crashed
  training flight kept in a second buffer, a quarter of each batch drawn from
  it) 97, 92, 119, 107 and 92, 127, 124, 121, with wind 10 crashes up to 17
  and wind 15 up to 49; a wider wind in training (wind 0-13, turbulence 0-1.3,
  so wind 15 with turbulence 1.5 stays outside) 85, 81, 75, 87 and 93, 82,
  79, 68; a replay buffer of 400,000, which keeps every transition of the run,
  77 and 87 at 200,000 steps as before, then 84, 82 and 91, 92. Across them
  seed 3 crashed 35-50 times under push 3, seed 2 32-37.
* Nor does the stand-still rule open the gate (scratch, 24 December): the
  kinds-weighted seeds' last checkpoints win 35, 26, 24 and 35% of the gate's
  240 flights against the start, and 35, 26, 24 and 34% with the one-flag
  rule, losing 23-33% of them by more than 5 points. The expert itself wins
  54% (chapter 6 shows it).
* Knowing the wind does not save the flights seeds 2 and 3 lose (24
  December, ``--inputs oracle`` with the same kinds, ``--average 1e-4
  --decay``, 400,000 steps, 5.0-5.2 minutes a run, two at a time): their
  checkpoints lost 87, 99, 100, 87 and 94, 117, 121, 115 suite flights,
  against 93 and 88 at the last checkpoints seeing the observation alone.
  Wind 15 crashed 25-31 and 22-38 times (10-25 for those seeds seeing the
  observation alone): the wind it is told of lies outside what training
  showed it, as the wind itself does. The gate refused all eight (0.15-0.52).
* Five more changes aimed at seeds 2 and 3 (scratch, 24 December, kinds
  weighted, ``--average 1e-4 --decay``, 400,000 steps, scored with the
  one-flag stand-still rule; without a change 87, 77, 78, 74 and 76, 87, 87,
  82), none a help: hidden layers of 256 units instead of 128 (the
  new units start with zero outgoing weights, so the run still starts as the
  expert; 7.3-8.0 minutes a run) 73, 82, 76, 76 and 83, 103, 87, 89; half the
  step size (5e-5) 75, 75, 68, 69 and 91, 83, 87, 89; epsilon 0.01 instead of
  0.05 72, 73, 74, 71 and 73, 73, 73, 83, and on seeds 0 and 1 76, 81, 82, 71
  and 89, 79, 68, 72, so the four last checkpoints lost 71, 72, 71 and 83
  against 60, 62, 74 and 82: a reshuffle; a cost at each touchdown (whenever
  a leg flag rises from none: 5 times the sideways speed in units/s plus 4
  times the tilt in radians) 126, 85, 84, 80 and 88, 107, 84, 76, with wind
  15 down to 13 and 5 crashes at the last checkpoints and pushed flights up
  (19-26 crashed by push 2, 39-53 by push 3); the tilt part alone (20 times
  the tilt in radians at each touchdown) 92, 82, 92, 88 and 88, 99, 87, 80,
  with wind 15 at 15-26 and 11-18 crashes. Over the 22 runs of this recipe
  and its changes scored this way (23-24 December) no last checkpoint lost
  fewer than 60, and only two lost 67 or fewer: seeds 0 and 1 without a
  change (60 and 62).
* What the learners lose (scratch, 24 December; the four seeds' last
  checkpoints of the kinds-weighted runs, with the one-flag rule: 60, 62, 74
  and 82). In wind 15 and the two pushes, 45 flights are lost by all four
  and by the expert (32 pushed by 3, 10 by 2, 3 in wind 15), which leaves
  each seed 22 more under the bar. The rest differ from seed to seed: of the
  flights in wind 15 that any of the four lost, 18 were lost by one of them
  only. Seeds 2 and 3 lose more pushed flights off the screen (push 2: 15
  and 16 against 8 and 8 for seeds 0 and 1; push 3: seed 3 39, the others
  20-27). In wind 15, 47 of the four's 50 crashes came after a leg had
  touched (a median 7.5-18 steps later), sliding sideways at a median 2.4-2.7
  units/s at the first touch, against 1.2-1.4 for the flights that landed.
  The slide is not what ends them: in the 8 steps after the touch the
  sideways speed fell on crashed and landed flights alike (a median 0.1-0.4
  units/s). What sets the crashes apart is the tilt at the touch (a median
  0.21-0.52 rad, against 0.09-0.15) and the main engine after it (a median
  35-88% of those 8 steps, against 12-38%).
* Twice the gradient steps (one every 2 env steps instead of 4; scratch, 24
  December, the same recipe, seeds 2 and 3): 74, 65, 82, 92 and 93, 96, 93,
  84 suite flights lost, against 87, 77, 78, 74 and 76, 87, 87, 82 without
  it, and 10.5 minutes a run, over the issue's 8.
* Ensembles across training seeds, with the one-flag stand-still rule
  (scratch, 24 December; the Q-values of the kinds-weighted runs' checkpoints
  averaged, no more training). The six pairs of the four seeds' last
  checkpoints lost 57, 67, 57, 68, 65 and 67 suite flights (each alone: 60,
  62, 74 and 82), all four together 62: a pair misses 67 once in six, a
  single run twice in four. But a pair is two runs, 11 minutes against the
  issue's 8, and the pairs of the same runs' checkpoints at 200,000 steps
  (two halves of that budget) lost 70-86. And the gate refuses them as it
  refuses one run: against the start they win 28-34% of its 240 flights
  (pairs 0+1 and 0+2: 30 and 28%; all four 34%; seed 0 alone 35%), with a
  median difference of -1.6 to -2.4 points and a mean of +7.5 to +10.7.
  Where the near-ties go (:func:`lunarlab.gate.near_tie_costs`, the four
  runs' last checkpoints without the rule, on the 126-152 pairs each where
  both flights land within 5 points): 0.65-1.75 points a pair lost, the
  main engine costing 1.9-3.9 points more and the legs touching 13-22 steps
  later than the start's, with 0.7-1.7 points won back on distance. They come
  down slower on every flight, which pays in a rough wind and costs fuel in
  a calm one; the expert, against the same start, touches 3 steps sooner and
  wins 0.4 points a pair. On fresh development seeds (scratch, 24 December,
  as ``--first-seed 100`` scores them; the expert loses 140, the bar allows
  70) the ensembles miss more of the bar: the six pairs lose 74-90 suite
  flights and all four together 72 (each alone 86, 78, 76 and 94); over the
  suite they gain +8.2 to +18.0 on the start, the four +15.4 [+7.4, +23.4]
  (the bar asks +20), at -1.8 to -3.2 in nominal physics; and 42-46 of the
  100 flights pushed by 3 are lost by every one of them. Four runs, four
  times the issue's budget, do not reach the bar there.
* Making the main engine cost twice the env's 0.3 a step in training, to
  make slow descents dear (scratch, 24 December, same recipe, seeds 0 and 1):
  88, 89, 79, 81 and 100, 83, 68, 74 suite flights lost with the rule
  (60 and 62 at the last checkpoints without it). The gate's share moved on
  one seed only: 26 and 47% won (35 and 26% without it), seed 1's
  near-ties now touching 7 steps later and even (+0.13 a pair), seed 0's
  still 17 steps later (-1.37).
* Nor does leaning on the expert where the two agree (scratch, 24 December,
  no more training): flying the argmax of the learner's Q-values plus the
  expert's, with the one-flag stand-still rule, was meant to keep the
  expert's calm landings (in calm states both have action gaps under a
  point, so the expert's ranking counts) and the learner's rough ones (where
  its gaps are tens of points). The last checkpoints of seeds 0 and 2 lost
  76 and 77 suite flights (60 and 74 alone) and won 45 and 32% of the gate's
  240 flights (35 and 24% alone): more failures, and still no gate.
* A margin against the main engine at evaluation (scratch, 24 December, no
  more training, the one-flag stand-still rule): the learner flies the argmax
  of its Q-values with the main engine's lowered by ``m`` points, so it fires
  only where the engine is worth more than ``m``. This tests the near-tie
  finding above: the learners lose the gate's calm pairs on main-engine fuel.
  It does move the gate, and it costs failures. Suite failures and the share
  of the gate's 240 flights won against the start (m = 0 from the rows
  above):

  ====  ==========  ==========  ==========  ==========  ==========
  seed  m = 0       m = 0.25    m = 0.5     m = 0.75    m = 1 / 2
  ====  ==========  ==========  ==========  ==========  ==========
  0     60, 35%     59, 49%     65, 53%     77, 58%     80, 60% / 130, 53%
  1     62, 26%                 59, 40%     66, 46%
  2     74, 24%                 81, 44%     84, 44%
  3     82, 35%                 77, 56%     87, 62%
  ====  ==========  ==========  ==========  ==========  ==========

  The margin buys 14 to 25 points of gate share at m = 0.5, and no seed gets
  both 67 failures or fewer and 55% of the gate's flights. Seeds 2 and 3 lose
  more than 67 at every margin. A margin at evaluation is not yet a recipe;
  chapter 6's agent would have to learn it or carry it.
* The same margin only in the air, high up (scratch, 24 December, no more
  training; the four runs retrained, reproducing seed 0's 60 failures and 35%
  of the gate): the main engine's Q lowered by ``m`` only while no leg flag
  reads 1 and the height (the observation's second number) is above ``h``, so
  the learner comes down faster from altitude and flies as it learned near
  the ground (with the one-flag stand-still rule, as above). ``--margins M,H
  ... --still`` scores every checkpoint once per such pilot (:class:`Pilot`);
  the table's row for seed 1 is ``--inputs none --seed 1 --steps 400000
  --every 400000 --kinds 0.1 0.3 0.1 0.5 --average 1e-4 --decay --margins
  0,0 1,0.5 1,0.25 2,0.25 2,0.5 --still``. Suite failures on
  ``dev_seeds(100)``, share of the gate's 240 flights won against the start,
  and whether every test of the bar holds (``bar``):

  ====  ==============  ==============  ==============  ==============  ==============
  seed  m = 0           m 1, h 0.5      m 1, h 0.25     m 2, h 0.25     m 2, h 0.5
  ====  ==============  ==============  ==============  ==============  ==============
  0     60, 35%         61, 48%, bar    59, 44%, bar    65, 54%         61, 47%
  1     62, 26%, bar    62, 38%, bar    67, 41%, bar    67, 58%, bar    71, 48%
  2     74, 24%         75, 44%         79, 43%         87, 46%         84, 43%
  3     82, 34%         81, 50%         83, 50%         79, 53%         80, 60%
  ====  ==============  ==============  ==============  ==============  ==============

  Up high the margin moves the failures by -3 to +13 (the margin everywhere
  cost seed 0 up to 20 at m = 1 or less) and lifts the gate's share by 9 to
  32 points. Seed 1 at ``m = 2, h = 0.25`` is the first checkpoint of any
  recipe here that meets every test of the bar on these development seeds
  and that the gate would accept (suite +22.9 [+13.7, +32.0] against the start,
  +54.1 against the expert, 67 failures, nominal +2.4 and none failed; 58% of
  the gate's flights won, 57% of its nominal ones). The same setting leaves
  seed 0 at 54% of the gate and +17.6 against the start, and seeds 2 and 3 at
  87 and 79 failures, and it is one of 20 cells, chosen on the same
  flights it is scored on, at the edge of both tests (67 of at most 67
  failures). On fresh development seeds it does not hold (``--first-seed 100``: the
  suite on ``dev_seeds(100, start=100)``, the gate's conditions on
  ``dev_seeds(60, start=100)``, where the expert loses 140 and the bar allows
  70; the benchmark reproduces seed 1's two cells, 4.6 minutes): seed 1 at ``m = 2, h = 0.25`` loses 72 flights and wins 50% of the
  gate (78 and 28% without the margin), seeds 0, 2 and 3 lose 81, 84 and 100
  (86, 76, 94 without) and win 45-50%. There the margin still lifts the
  gate's share, by 14 to 23 points, and moves the failures by -6 to +8; and
  the same checkpoints lose 76-94 flights there against 60-82 on the first
  100 seeds, so which seeds score a recipe moves its count as much as the
  training seed does. On seed 0, a margin in the air at any height costs
  flights (``m = 2``: 85, 57%; ``m = 3``: 111, 46%), and so do larger ones up
  high (``m = 3, h = 0.25``: 65, 46%; ``m = 5``: 93-104), which also lose
  3 to 11 points of the nominal score. So the gate gives way to a margin;
  what stops the recipe is the failures, on every training seed once the
  seeds scored are fresh.
* Learning from rescued flights trades the other way (scratch, 24 December,
  the same recipe, seeds 0 and 1, 4.8 minutes a run, two at a time): each
  training flight that crashed was replayed, as :func:`lunarlab.rescue.rescue`
  replays one, with up to 16 random windows of one fixed action and the greedy
  learner flying on after the window, and the first window that landed was
  written into the replay buffer from its start, as real transitions of a
  flight that came to rest (100,000 env steps of replays at most, a quarter of
  the run's). Of 142 and 131 crashed training flights 47 and 46 were saved
  (push: 30 of 120 and 28 of 110; wind: 14 of 19 and 14 of 16) before the cap
  was reached at 300,000 and 400,000 steps. The last checkpoints, with the
  one-flag stand-still rule, lost 97 and 94 suite flights (60 and 62 without
  the replays; wind 15: 30 and 28, against 13 and 13) and won 58 and 47% of
  the gate's flights (35 and 26%; nominal ones 63 and 38%, against 12%), 79
  and 70% with the margin ``m = 2, h = 0.25`` (113 and 93 failures). So the
  landings a lucky window found teach the learner to come down sooner and
  cheaper, which wins the calm near-ties and crashes in the rough wind: the
  same trade between the gate and the failures as the margin's, steeper.
* Nor does an ensemble trained on one stream of experience (scratch, 24
  December, the same recipe, seeds 0 and 1): two Q-networks, both starting as
  the expert, each drawing its own minibatches from the shared buffer against
  its own target network, the lander flying the argmax of their mean. Their
  moving averages' mean at 400,000 steps lost 76 and 80 suite flights with the
  one-flag stand-still rule (60 and 62 for the single runs; wind 15: 21 and
  19, against 13 and 13) and won 23 and 20% of the gate's flights. Twice the
  gradient steps cost twice the time: 9.5 minutes a run, two at a time, over
  the issue's 8. The pairs of separate runs above (57-68) had differed in
  their data as well; two networks fed the same data do not.
* Nor does a switch between the expert and the learner (scratch, 25
  December, no more training, the one-flag stand-still rule; the four
  kinds-weighted runs' last checkpoints, 60, 62, 74 and 82 suite flights lost
  and 35, 26, 24 and 34% of the gate won on their own): the expert flies
  unless the learner's Q-value of the expert's action lies more than ``d``
  points below the learner's best, and then the learner flies its argmax. The
  hope was the expert's calm landings on the gate's near-ties (it wins 54% of
  the gate's flights against the start: 55, 57, 55 and 50% of its nominal,
  wind, gravity and push ones, where the four learners win 12-32, 28-38, 15-32
  and 33-47%) and the learner's steering where its gaps are large. Suite
  failures on ``dev_seeds(100)`` and the share of the gate's 240 flights won:

  ====  ==========  ==========  ==========  ==========
  seed  d = 0.3     d = 1       d = 2       d = 3
  ====  ==========  ==========  ==========  ==========
  0     62, 40%     61, 42%                 71, 53%
  1     64, 31%     76, 41%                 81, 56%
  2                 84, 41%     77, 54%     92, 62%
  3                 85, 43%     77, 51%     81, 56%
  ====  ==========  ==========  ==========  ==========

  The same frontier as the margin's: a larger ``d`` wins more of the gate and
  loses more flights, and no cell has both 67 failures or fewer and 55% of
  the gate. A mix can win more near-ties than either pilot alone (seed 2 at
  ``d = 3``: 62%, the expert 54%), so what the gate asks of a calm pilot can
  be had; what it costs is flights in the rough.
* Seeing the wind's traces does not move that frontier either (scratch, 25
  December, ``--inputs history`` with the same recipe, seeds 0 and 1, 5.2 and
  5.6 minutes, two at a time): the last checkpoints lost 74 and 73 suite
  flights (wind 15: 20 and 19 crashes, against 13 and 13 seeing the
  observation alone) and won 48 and 33% of the gate; as a switch to the
  expert, 74 and 73 at ``d = 1`` (48 and 43%), 89 and 87 at ``d = 3`` (53 and
  56%).
* Nor would a pilot that knew the conditions (scratch, 25 December, an oracle
  bound): the learner flies every flight whose wind is at least ``W`` or whose
  push is at least ``P``, the expert the others, both with the one-flag
  stand-still rule (the expert alone then loses 126 suite flights and wins
  54.2% of the gate). With ``W = 7, P = 2`` (the learner flies 18% of the
  gate's flights and the suite's winds and pushes, the expert its gravities)
  the four seeds lose 66, 68, 78 and 86 suite flights and win 54.6, 56.2, 53.7
  and 53.7% of the gate; ``W = 5, P = 1.5`` wins 51-54%, ``W = 9, P = 2.5``
  55-56% at 86-100 failures. The two best training seeds sit on the corner's
  edge (seed 0 at 54.6%, 0.4 points short of the gate, seed 1 one flight over
  67, where the expert's 6 failures under gravity -11.5, against none for
  those learners, make the difference), and seeds 2 and 3 miss the failures by
  11 and 19 whoever flies the calm flights: knowing the regime would not make
  the recipe meet the bar on three training seeds.
* Nor does flying the failures again (scratch, 25 December, the same recipe,
  seeds 2 and 3, 5.7 and 5.8 minutes, two at a time): each training flight
  that crashed or hovered went on a list of hard levels (its seed and
  condition), and a new episode re-flew one of them with probability 0.3, up
  to 3 tries a level (102 and 104 levels listed, 249 and 260 replays, 35 and
  32 of them landed; the list ran dry, so the failures set the share). With
  the one-flag stand-still rule the last checkpoints lost 72 and 78 suite
  flights (74 and 82 without the replays) and won 40 and 43% of the gate; on
  fresh development seeds (``dev_seeds(100, start=100)``, at most 70) 75 and
  85 (76 and 94 without). Within one training seed's swing, and over the bar
  on both sets of seeds.
* Nor do minibatches of 512 instead of 128 (scratch, 25 December, the same
  recipe, seeds 2 and 3, 8.1 minutes a run, two at a time: at the issue's
  limit): seed 3's last checkpoint lost 71 suite flights (82 with 128) and 72
  on fresh seeds (94), while seed 2's lost 153 and 145 (74 and 76), more than
  the expert, 17 of them under gravity -11.5; they won 37 and 28% of the
  gate (24 and 34% with 128). Four times the data a gradient step, at the
  same step size, makes the swing from one training seed to the next
  larger, not smaller.
* Nor do these changes of what the learner trains on, or of how it picks its
  action (scratch, 25 December, the same recipe, 4.2-4.8 minutes a run unless
  said, two at a time, scored with the one-flag stand-still rule; without a
  change seeds 0 to 3 lose 60, 62, 74 and 82 suite flights, 13, 13, 17 and 16
  of them in wind 15, where they lose most above the flights that every pilot
  loses, next bullet):

  * the touchdown cost (5 times the sideways speed plus 4 times the tilt,
    charged when a leg flag first rises) only in the wind kind's training
    flights, so that pushed flights learn as before: seeds 2 and 3 lost 75
    and 75 (wind 15: 18 and 10); at twice the cost 81 and 84 (18 and 19);
  * gusts in the wind kind's training flights (while no leg touches, each
    step starts with probability 0.01 a sideways force uniform in [-20, 20]
    that holds for 25 steps, about 2 units/s of sideways speed): 81 and 78
    (wind 15: 17 and 16);
  * more wind in training, ``--kinds 0.1 0.5 0.1 0.3``: seeds 0 to 3 lost 85,
    74, 93 and 65 (wind 15: 28, 15, 30 and 16). Seed 3's last checkpoint met
    every test of the bar on these seeds (65 failures, suite +21.3 [+11.2,
    +31.1] against the start, nominal -0.1) and the gate refused it (27% of
    its flights won); seed 2's won 62% of the gate and lost 93. The four
    lost 79 on average, against 69.5 with the weights above;
  * a diagnostic, not a recipe (it would leave wind 15 inside the training
    distribution): the wind kind drawn up to wind 15 and turbulence 1.5
    instead of 10 and 1. Seeds 0 and 1 lost 70 and 90, 18 and 30 of them in
    wind 15 (13 and 13 without). So what the learners lose in wind 15 is not
    the price of a wind they never trained in;
  * no training: ensembles of the four checkpoints (without the stand-still
    rule their mean lost 67, above). With the rule, the argmax of the mean of
    their Q-values loses 62 (wind 15: 6), and a pessimistic one, the mean
    minus ``k`` times their spread, 61 at ``k = 0.5``, 66 at ``k = 1`` and
    89 at ``k = 3``. On fresh development seeds (``start=100``, at most 70)
    the mean of all four loses 72. The mean of two (each of the six pairs)
    loses 57-68 on the first 100 seeds (63.5 on average; the four alone
    69.5) and 74-90 on fresh ones (79.7; alone 83.5). So averaging takes
    wind 15 down on the first 100 seeds (6-13 failures a pair, against
    13-17 alone) and leaves the pushes where they were; flown as they
    learned, even four runs, over twice the issue's budget, miss the bar on
    fresh seeds (with a margin they meet it, below);
  * an ensemble inside one run, bootstrapped heads: the expert's hidden
    layers shared, four copies of its last layer (so the run still starts
    as the expert), each training flight flown by one head drawn at random,
    each transition kept for each head with probability 0.5, each head
    learning Double DQN against its own target head, the mean of the four
    flying the scored flights (7.1 and 7.4 minutes a run). Seeds 2 and 3
    lost 81 and 79 suite flights (74 and 82 with one head; wind 15: 21 and
    18), and 87 and 84 on fresh seeds (76 and 94). Heads that share their
    hidden layers do not buy what separate runs do.

* The one pilot that met every test of the bar on both sets of development
  seeds (scratch, 25 December, no more training) is over the issue's budget:
  the mean of the four runs' Q-values, flown with the main-engine margin up
  high (``m = 2, h = 0.25``) and the one-flag stand-still rule. On
  ``dev_seeds(100)`` it lost 62 suite flights (at most 67), suite +24.0
  [+14.8, +33.2] against the start and +55.2 [+42.3, +69.1] against the
  expert, nominal +2.9 with none failed, and won 55.0% of the gate's 240
  flights, the least the gate takes. On fresh development seeds (the suite on
  ``dev_seeds(100, start=100)``, the gate on ``dev_seeds(60, start=100)``) 70
  (at most 70), +22.3 [+14.0, +30.7] and +47.6 [+35.5, +60.6], nominal +0.7,
  60% of the gate. Without the margin it lost 62 and 72 and won 34 and 31% of
  the gate. It is one agent made of four 400,000-step runs, about 18 minutes
  of training on one core against the issue's 8, and it sits on the edge of
  two tests. Four runs that fit the budget do not do it: four runs of 175,000
  steps (training seeds 10 to 13, 1.7-2.0 minutes each, 7.4 in all) lost 78
  and 83 with the margin (82 and 85 without), nominal -4.3 and -3.4, and won
  38 and 43% of the gate. Nor does it hold for four other runs of the same
  recipe: training seeds 4 to 7, run the same way (4.1-4.2 minutes each, two
  at a time), lost 165, 83, 107 and 67 suite flights on ``dev_seeds(100)`` one
  by one (seed 4: 47 in wind 15 and 32 under gravity -11.5, more than the
  expert's 135 in all), and their mean lost 81 and 89 on the two sets of
  seeds, 88 and 92 with the margin (72 and 68% of the gate won). Seeds 0 to 3,
  on which the recipe and every change above were tried, were kind to it: over
  the eight training seeds the recipe loses 87.5 suite flights on the first
  100 development seeds, not 69.5. Nor does averaging more runs reach the
  bar (scratch, 25 December, no more training): the mean of all eight runs'
  Q-values, about 35 minutes of training on one core, lost 67 and 80 suite
  flights on the two sets of seeds (at most 67 and 70). With the margin it
  lost 64 and 79 and won 65 and 64% of the gate; it met every test on the
  first 100 seeds (suite +26.2 [+17.4, +35.1] against the start) and missed
  two on the fresh ones, the failures (79) and the suite's gain on the start
  (+19.8 [+11.7, +28.2], where the bar asks +20). With the margin, pushed by
  3 it lost 33 and 44 flights, against 29 and 35 that every pilot loses, and
  it lost 13 and 17 in wind 15 (without it: 35 and 45, 12 and 15).

* The flights every pilot loses (scratch, 25 December, no training): ten
  pilots (the expert, the start, and eight 400,000-step learners: the four
  above, and seeds 2 and 3 with level replay and with minibatches of 512,
  each with the one-flag stand-still rule) flew the suite's winds and pushes.
  On ``dev_seeds(100)`` every one of them lost 2 of the flights in wind 15,
  8 pushed by 2 and 29 pushed by 3, and none in wind 10: 39 flights of the 67
  the bar allows. On fresh development seeds (``start=100``) 0, 8 and 35,
  43 of at most 70 (the eight learners alone: 0, 10 and 36). The pushes are
  nearly all or nothing: of the first 100 seeds' flights pushed by 3, 51 were
  landed by all eight learners, 29 lost by all eight and 20 lost by some.
  Wind 15 is a hazard spread thin: seven of the learners lost 13-18 of its
  flights (the eighth 48), 64 of them were lost by at least one learner and
  2 by all eight. What the bar leaves to a learner, then, is 24-28 flights
  beyond those every pilot loses, where the recipe's four learners on seeds
  0 to 3 spend 21-43 on the first 100 seeds (13-17 in wind 15 alone, outside
  the training distribution) and 33-51 on fresh ones. Over both seed sets
  those four lost 76.5 flights per 100 seeds on average, 0.56 of the
  expert's 137.5: to meet the bar on three training seeds with any
  confidence a recipe would need at least a quarter fewer failures, half of
  those it has above the floor, and more than that on training seeds 4 to 7
  (87.5 over the eight on the first 100 seeds, above).
* Changes aimed at that swing from one training seed to the next
  (scratch, 25 December, the same recipe, the one-flag stand-still rule;
  suite failures on ``dev_seeds(100)``, at most 67), none a help:

  * Smoothing (no more training): the argmax of the Q-values averaged over 16
    fixed copies of the observation, its first six numbers jittered by
    Gaussian noise of spread ``s``. Seed 2's last checkpoint lost 74, 72, 70,
    71, 66 and 62 flights at ``s`` = 0, 0.01, 0.03, 0.06, 0.1 and 0.15, and
    434 at 0.2, where it stops landing; at 0.1 seed 0 lost 56 (60) and seed 3
    72 (82), and seed 4 134 at 0.06 (164 at ``s = 0`` in this loop, 165 in the
    others). Wind 15 falls (seed 3: 16 flights lost to 8), the pushes stay.
    The returns pay for it: at ``s = 0.1`` seed 0 flies nominal physics 8.5
    points below the start and gains +12.2 [+2.3, +21.6] over the suite, and
    wins 10% of the gate (35% unsmoothed). A smoothed Q picks the best action
    for the neighbourhood, not for the state, and in calm flight the Q-gaps
    are smaller than what it averages.
  * An anchor to the expert's weights (L2-SP: ``0.01`` times their squared
    distance from the expert's, added to the TD loss). Without it a run's
    weights move 190-306 in squared distance, 90% of it in the middle layer,
    and as far on runs that end well as on runs that end badly (seed 4, the
    worst, 199); the anchor holds seed 4's to 71. Training seeds 0 to 7 then
    lost 78, 74, 83, 64, 86, 86, 82 and 70 flights (60, 62, 74, 82, 165, 83,
    107 and 67 without): 77.9 on average against 87.5 (seed by seed -9.6,
    bootstrap 95% CI [-32.8, +7.5]: no gain shown), the median about the same
    (80 and 78), the standard deviation 8.0 against 34.7. Seeds 2 and 6 flew
    nominal physics +1.3 and +0.0 against the start and won 48 and 36% of the
    gate (seed 2: 24% without). The tail goes and the two best go with it: one
    run of the eight (seed 3) loses 67 or fewer, against three without. A
    weaker anchor (``0.002``) gave seeds 2 and 4 71 and 95 (seed 4: nominal
    -6.5); the same anchor over 600,000 steps (7.0 minutes a run, two at a
    time) 94 and 95. The mean of anchored runs 2, 4 and 6 (over three times
    the issue's budget) lost 70, suite +18.9 [+10.0, +27.8] against the start,
    and 75 with the main-engine margin (``m = 2, h = 0.25``; 68% of the gate).
  * The bad runs go wrong from the start, step by step, not in a late
    blow-up (seeds 4 and 6 retrained with a checkpoint every 100,000 steps,
    their last ones reproducing 165 and 107): their checkpoints lost 97,
    111, 144 and 165 and 86, 86, 95 and 107 suite flights (wind 15: 30 to 47
    and 25 to 34), and 57, 58, 79, 87 and 49, 46, 53, 59 of the 360
    validation flights (the gate's 60 seeds under the suite's conditions).
    Those flights rank the checkpoints as the suite does, so choosing one
    by them (100,000 and 200,000 steps) would keep 97 and 86: no early
    checkpoint of a bad run is near the bar.
  * Chapter 6's per-step safety cost (:func:`lunarlab.selfplay.safety_cost`,
    weight 1 as self-play uses it) taken off the training reward, since the
    bad runs' extra failures are crashes (seed 4: 165 crashes, no hovers;
    32 under gravity -11.5 and 24 in wind 10, inside the training
    distribution): training seeds 0, 1, 4 and 6 lost 76, 79, 83 and 80
    suite flights (60, 62, 165 and 107 without; 3.9-4.1 minutes a run, two
    at a time), nominal -0.6, -2.3, -3.7 and +1.1, 22-42% of the gate won.
    The same as the anchor: the bad runs come back to about 80 and the good
    ones go up to it.
  * A third change, with no aim at all, does the same, which warns against
    reading the two above as fixes: 50,000 env steps before the first
    gradient step instead of 10,000 (``learning_starts``, nothing else
    changed; 3.3-3.4 minutes a run) gave seeds 4 and 6 86 and 77 suite
    flights. Any change re-rolls a run, and 165 and 107 may have been draws
    from the recipe's tail. Over the three changes, 14 runs lost 64-86
    (the same training seeds without them: 60-165): they gather about 80,
    which seeds 0 and 1 (60 and 62) beat, by luck as far as these runs
    tell.
  * One step of policy iteration, to take the learner's own drift out of what
    it trains on (scratch, 25 December, seeds 2 and 4, 4.5-4.6 minutes a run,
    two at a time): the lander flew the expert (epsilon 0.05) for all 400,000
    steps and the TD target bootstrapped on the expert's action at the next
    state, so the network learned the expert's Q-values under the training
    conditions, and the pilot scored is the argmax of those. The two lost 453
    and 467 suite flights (seed 2's all crashes but one hover); seed 2's flew
    nominal physics at -83.5 (63 of 100 crashed) and picked the expert's
    action in 43% of the states of its own nominal flights. Why: each other
    action is tried in about 1.25% of the states (epsilon over four actions),
    so its Q-value is learned from little data and never corrected by flying
    it; in the states of the expert's nominal flights (20 development seeds)
    the best of the four Q-values lies 19.0 and 10.9 points above their mean
    on average (1.7-1.9 for three of the recipe's learners, 1.3 for the
    expert), and the argmax picks that noise. Double DQN corrects such an
    error by flying the action it overrates; learning a fixed policy's values
    does not.
  * More experience for each gradient step (scratch, 25 December, seeds 2
    and 3, 7.0-7.3 minutes a run, two at a time): 1,600,000 env steps with
    one gradient step every 16 (``train_frequency``) instead of 400,000 and
    every 4, so the same 100,000 gradient steps learn from four times the
    flights, as four separate runs do between them. The last checkpoints
    lost 120 and 92 suite flights (74 and 82 without) and 120 and 86 on fresh
    development seeds (76 and 94); gravity -11.5, inside the training
    distribution, took 21 and 9 of them, and wind 15 took 39 and 22. With
    the margin (``m = 2, h = 0.25``) 141 and 99, and 50 and 69% of the gate.
    The other way, 200,000 env steps with one gradient step every 2 (the
    same 100,000 gradient steps on half the flights; 3.7 and 4.1 minutes a
    run), the two seeds lost 76 and 83, and 88 and 88 on fresh seeds,
    gaining +10.6 and +1.8 over the suite against the start (the bar asks
    +20). Replaying each flight less makes a run worse, not steadier, and
    replaying it more makes it no better: what separate runs average out is
    not a want of data.
  * A touchdown rule at evaluation (scratch, 25 December, no training),
    since the crashes in wind 15 come with a tilt at the touch and the main
    engine after it (above): the main engine is not fired while a leg flag
    reads 1 and the tilt exceeds ``A``. Seeds 0 and 1 lost 67 and 72 suite
    flights at ``A = 0.25`` rad and 72 and 80 at ``A = 0.15`` (60 and 62
    without; wind 15: 18 and 21, then 22 and 25, against 13 and 13). The
    engine after the touch is the learner trying to save the flight, not
    what ends it.

On one core of the course's 2-core machine (two runs at a time) a run of
400,000 steps took 5.4-5.9 minutes, its four checkpoints' rows included; one
of 1,000,000 took 9-14, before the rows held the gate's flights.

The network's inputs hold a little history, which the course's agents (a
function of one observation) cannot take; so :func:`fly` is
``run_episodes``'s lockstep loop with the inputs kept per episode, and a test
checks that with the observation alone it flies exactly as ``run_episodes``.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import time

import numpy as np
import torch
from torch import nn

import lunarlab  # noqa: F401  (one torch thread)
from lunarlab import agents, gate
from lunarlab.contacts import replay_contacts
from lunarlab.dqn import DQNConfig, NStepWriter, ReplayBuffer, double_dqn_target, load_expert
from lunarlab.envs import (ACTION_NAMES, MAX_STEPS, N_ACTIONS, OBS_DIM, ROBUSTNESS_SUITE, TRAIN_SEED_LIMIT,
                           check_seeds_allowed, check_training_seed, dev_seeds, eval_seeds_locked, make_env)
from lunarlab.evaluate import compare, evaluate, evaluate_suite, from_episodes
from lunarlab.progress import progress_bar
from lunarlab.rescue import standing_still
from lunarlab.rollout import Episode
from lunarlab.selfplay import CONDITION_KINDS, GATE_SEEDS, SelfPlayConfig, draw_condition
from lunarlab.verdicts import robustness_bar

EXTRA_INPUTS = {"none": 0, "history": OBS_DIM + N_ACTIONS, "oracle": 2}
MAIN_ENGINE = ACTION_NAMES.index("main engine")


# ------------------------------------------------------------------ what the pilot sees

def wind_ahead(env) -> np.ndarray:
    """The wind force and turbulence torque LunarLander applies at its next step (0 while a leg touches)."""
    u = env.unwrapped
    if not u.enable_wind or u.legs[0].ground_contact or u.legs[1].ground_contact:
        return np.zeros(2, np.float32)

    def shape(k):  # Gymnasium's wind: tanh(sin(0.02 k) + sin(0.01 pi k)), k the wind's step index
        return math.tanh(math.sin(0.02 * k) + math.sin(math.pi * 0.01 * k))

    return np.array([shape(u.wind_idx) * u.wind_power / 10, shape(u.torque_idx) * u.turbulence_power], np.float32)


class Inputs:
    """One environment's network inputs: the observation, then what ``kind`` adds."""

    def __init__(self, kind: str):
        if kind not in EXTRA_INPUTS:
            raise ValueError(f"unknown inputs {kind!r}: one of {list(EXTRA_INPUTS)}")
        self.kind = kind

    def first(self, env, obs) -> np.ndarray:
        self.last = obs.copy()
        return self.next(env, obs, None)

    def next(self, env, obs, action) -> np.ndarray:
        if self.kind == "none":
            x = obs
        elif self.kind == "history":
            last_action = np.zeros(N_ACTIONS, np.float32)
            if action is not None:
                last_action[action] = 1
            x = np.concatenate([obs, obs - self.last, last_action])
        else:
            x = np.concatenate([obs, wind_ahead(env)])
        self.last = obs.copy()
        return np.asarray(x, np.float32)


def widened(net: nn.Module, extra: int) -> nn.Module:
    """A copy of ``net`` whose first layer takes ``extra`` more inputs, with zero weights: the same function."""
    net = copy.deepcopy(net)
    first = net.body[0]
    wide = nn.Linear(first.in_features + extra, first.out_features)
    with torch.no_grad():
        wide.weight.zero_()
        wide.weight[:, :first.in_features] = first.weight
        wide.bias.copy_(first.bias)
    net.body[0] = wide
    return net


# ------------------------------------------------------------------ flying it

@dataclasses.dataclass(frozen=True)
class Pilot:
    """How a checkpoint's Q-values become actions when it is scored (training flies the plain
    argmax): with ``margin`` > 0, the main engine's Q is lowered by ``margin`` while no leg flag
    reads 1 and the height (the observation's second number) is above ``height``; with
    ``still``, the lander does nothing once at least one leg flag reads 1 and it moves slower
    than 0.5 units/s and turns slower than 0.25 rad/s (the one-flag stand-still rule)."""

    margin: float = 0.0
    height: float = 0.0
    still: bool = False

    def __post_init__(self):
        if not (math.isfinite(self.margin) and self.margin >= 0 and math.isfinite(self.height)):
            raise ValueError(f"Pilot(margin={self.margin!r}, height={self.height!r}): a margin >= 0 and a height, "
                             "both finite")

    @property
    def name(self) -> str:
        parts = [f"margin {self.margin:g} above {self.height:g}"] if self.margin else []
        parts += ["still"] if self.still else []
        return ", ".join(parts) or "argmax"

    def actions(self, q: np.ndarray, obs: np.ndarray) -> np.ndarray:
        q = np.array(q, dtype=np.float64)
        flags = (obs[:, 6] == 1) | (obs[:, 7] == 1)
        q[~flags & (obs[:, 1] > self.height), MAIN_ENGINE] -= self.margin
        actions = q.argmax(1)
        if self.still:       # rescue's rule on both flags, with either flag standing for both
            either = np.array(obs, dtype=np.float32)
            either[:, 6:8] = flags[:, None]
            actions[standing_still(either)] = 0
        return actions


def fly(net: nn.Module, kind: str, seeds, perturbation=None, pilot: Pilot = Pilot()) -> list[Episode]:
    """Greedy episodes of ``net`` (fed :class:`Inputs` of ``kind``, its Q-values turned into actions
    by ``pilot``), all seeds in lockstep, like ``run_episodes``; ``perturbation`` is one condition for
    every seed, or a list of one per seed."""
    seeds = [int(s) for s in seeds]
    check_seeds_allowed(seeds)
    conditions = list(perturbation) if isinstance(perturbation, (list, tuple)) else [perturbation] * len(seeds)
    if len(conditions) != len(seeds):
        raise ValueError(f"need one perturbation per seed: {len(seeds)} seeds, {len(conditions)} perturbations")
    envs = [make_env(p) for p in conditions]
    inputs = [Inputs(kind) for _ in seeds]
    first = [env.reset(seed=s)[0] for env, s in zip(envs, seeds)]
    x = np.stack([inp.first(env, o) for inp, env, o in zip(inputs, envs, first)])
    trace = [{"obs": [o], "act": [], "rew": [], "term": False} for o in first]
    active = list(range(len(seeds)))
    for t in range(MAX_STEPS):
        with torch.no_grad():
            actions = pilot.actions(net(torch.from_numpy(x[active])).numpy(), x[active, :OBS_DIM])
        still = []
        for i, a in zip(active, actions):
            o, r, term, trunc, _ = envs[i].step(int(a))
            trace[i]["obs"].append(o)
            trace[i]["act"].append(int(a))
            trace[i]["rew"].append(float(r))
            x[i] = inputs[i].next(envs[i], o, int(a))
            trace[i]["term"] = bool(term)
            if not (term or trunc or t == MAX_STEPS - 1):
                still.append(i)
        active = still
        if not active:
            break
    for env in envs:
        env.close()
    return [Episode(seed=s, observations=np.array(r["obs"], np.float32), actions=np.array(r["act"], np.int64),
                    rewards=np.array(r["rew"]), terminated=r["term"], truncated=not r["term"])
            for s, r in zip(seeds, trace)]


def scored(net: nn.Module, kind: str, name: str, seeds, pilot: Pilot = Pilot()) -> tuple[dict, object]:
    """``net`` under every condition of the robustness suite, and under nominal physics."""
    suite = {c: from_episodes(fly(net, kind, seeds, p, pilot), name, p) for c, p in ROBUSTNESS_SUITE.items()}
    return suite, from_episodes(fly(net, kind, seeds, pilot=pilot), name)


# ------------------------------------------------------------------ fine-tuning

@dataclasses.dataclass(frozen=True)
class FineTune:
    """Double DQN from the expert's network: the expert's recipe (read from ``DQNConfig``),
    with a small constant step size and epsilon."""

    inputs: str = "none"
    seed: int = 0
    steps: int = 1_000_000
    every: int = 100_000          # env steps between checkpoints
    lr: float = 1e-4
    epsilon: float = 0.05
    crash_cost: float = 0.0       # extra points lost in training when a flight crashes (the env's own -100 stays)
    average: float = 0.0          # > 0: checkpoints are an average of the online net's weights (EMA, this rate a step)
    decay: bool = False           # the step size falls linearly from lr to 0 over the run
    kinds: tuple | None = None    # weights of the kinds of condition (CONDITION_KINDS' order); None: all alike
    n_envs: int = DQNConfig.n_envs
    n_step: int = DQNConfig.n_step
    gamma: float = DQNConfig.gamma
    buffer_size: int = DQNConfig.buffer_size
    learning_starts: int = DQNConfig.learning_starts
    train_frequency: int = DQNConfig.train_frequency
    batch_size: int = DQNConfig.batch_size
    tau: float = DQNConfig.tau
    max_grad_norm: float = DQNConfig.max_grad_norm
    adam_eps: float = DQNConfig.adam_eps

    def __post_init__(self):
        if self.inputs not in EXTRA_INPUTS:
            raise ValueError(f"FineTune.inputs={self.inputs!r}: one of {list(EXTRA_INPUTS)}")
        check_training_seed(self.seed)
        if not (math.isfinite(self.crash_cost) and self.crash_cost >= 0):
            raise ValueError(f"FineTune.crash_cost={self.crash_cost!r}: a cost, finite and >= 0")
        if not 0 <= self.average < 1:
            raise ValueError(f"FineTune.average={self.average!r}: an EMA rate in [0, 1) (0: no average)")
        if self.kinds is not None and not (len(self.kinds) == len(CONDITION_KINDS)
                                           and all(math.isfinite(w) and w >= 0 for w in self.kinds)
                                           and sum(self.kinds) > 0):
            raise ValueError(f"FineTune.kinds={self.kinds!r}: {len(CONDITION_KINDS)} weights >= 0, one per kind "
                             f"{CONDITION_KINDS}, not all 0")
        if not 0 < self.every <= self.steps or self.steps % self.every or self.every % self.n_envs:
            raise ValueError(f"FineTune: steps ({self.steps}) must be a multiple of every ({self.every}), "
                             f"and every a positive multiple of the {self.n_envs} environments stepped together")


def step_size(cfg: FineTune, step: int) -> float:
    """Adam's step size after ``step`` env steps: ``cfg.lr``, or with ``cfg.decay`` falling linearly to 0."""
    return cfg.lr * (1 - step / cfg.steps) if cfg.decay else cfg.lr


def fine_tune(expert: nn.Module, cfg: FineTune, checkpoint, progress: bool = True) -> None:
    """Train; call ``checkpoint(step, greedy copy of the network)`` every ``cfg.every`` env steps
    (with ``cfg.average``, of the moving average of its weights)."""
    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)
    q = widened(expert, EXTRA_INPUTS[cfg.inputs]).train()
    target = copy.deepcopy(q).eval()
    flown = copy.deepcopy(q).eval() if cfg.average else q   # what the checkpoints are
    opt = torch.optim.Adam(q.parameters(), lr=cfg.lr, eps=cfg.adam_eps)
    buffer = ReplayBuffer(cfg.buffer_size, rng)
    width = OBS_DIM + EXTRA_INPUTS[cfg.inputs]   # the buffer stores network inputs, not observations
    buffer.obs, buffer.next_obs = (np.zeros((cfg.buffer_size, width), np.float32) for _ in range(2))
    writers = [NStepWriter(buffer, cfg.n_step, cfg.gamma) for _ in range(cfg.n_envs)]
    envs, inputs = [None] * cfg.n_envs, [Inputs(cfg.inputs) for _ in range(cfg.n_envs)]

    def new_episode(i: int) -> np.ndarray:
        if cfg.kinds is None:
            kind = rng.integers(len(CONDITION_KINDS))
        else:
            kind = rng.choice(len(CONDITION_KINDS), p=np.asarray(cfg.kinds) / sum(cfg.kinds))
        envs[i] = make_env(draw_condition(CONDITION_KINDS[kind], rng))
        return inputs[i].first(envs[i], envs[i].reset(seed=int(rng.integers(0, TRAIN_SEED_LIMIT)))[0])

    x = np.stack([new_episode(i) for i in range(cfg.n_envs)])
    step, budget = 0, 0.0
    bar = progress_bar(total=cfg.steps, disable=not progress, desc=f"fine-tune ({cfg.inputs})", unit="step",
                       unit_scale=True)
    while step < cfg.steps:
        with torch.no_grad():
            actions = q(torch.from_numpy(x)).argmax(1).numpy()
        actions = np.where(rng.random(cfg.n_envs) < cfg.epsilon, rng.integers(N_ACTIONS, size=cfg.n_envs), actions)
        for i in range(cfg.n_envs):
            o, r, term, trunc, _ = envs[i].step(int(actions[i]))
            x_next = inputs[i].next(envs[i], o, int(actions[i]))
            crashed = term and r <= -100
            writers[i].step(x[i].copy(), int(actions[i]), float(r) - cfg.crash_cost * crashed, x_next, term, trunc)
            if term or trunc:
                envs[i].close()
                x_next = new_episode(i)
            x[i] = x_next
        step += cfg.n_envs
        bar.update(cfg.n_envs)
        if step >= cfg.learning_starts:
            budget += cfg.n_envs / cfg.train_frequency
            for group in opt.param_groups:
                group["lr"] = step_size(cfg, step)
            while budget >= 1:
                budget -= 1
                obs, act, ret, next_obs, done, discount = buffer.sample(cfg.batch_size)
                with torch.no_grad():
                    y = double_dqn_target(ret, q(next_obs), target(next_obs), done, discount)
                loss = nn.functional.mse_loss(q(obs).gather(1, act.unsqueeze(1)).squeeze(1), y)
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(q.parameters(), cfg.max_grad_norm)
                opt.step()
                with torch.no_grad():
                    torch._foreach_lerp_(list(target.parameters()), list(q.parameters()), cfg.tau)
                    if cfg.average:
                        torch._foreach_lerp_(list(flown.parameters()), list(q.parameters()), cfg.average)
        if step % cfg.every == 0:
            checkpoint(step, copy.deepcopy(flown).eval())
    bar.close()


# ------------------------------------------------------------------ the rows

def gate_seeds(first: int = 0) -> list[int]:
    """The gate's paired seeds: chapter 6's own (``GATE_SEEDS``), or with ``first`` > 0 as many
    development seeds from the ``first``-th one, for a check on flights the tuning did not see."""
    return list(GATE_SEEDS) if first == 0 else dev_seeds(len(GATE_SEEDS), start=first)


def references(episodes: int, first: int = 0) -> dict:
    """What every checkpoint is held against, on ``dev_seeds(episodes, start=first)``: the expert's
    suite, and chapter 6's start (the DAgger student) over the suite, in nominal physics and on the
    gate's flights (:func:`gate_seeds`)."""
    expert, _ = load_expert(progress=False)
    start = agents.load("dagger", progress=False).policy
    seeds, paired = dev_seeds(episodes, start=first), gate_seeds(first)
    return {"expert": expert, "seeds": seeds, "gate seeds": paired,
            "expert suite": evaluate_suite(expert, "expert", seeds),
            "start suite": evaluate_suite(start, "DAgger", seeds), "start nominal": evaluate(start, "DAgger", seeds),
            "start gate": {kind: r[0] for kind, r in gate.gate_returns(start, [], paired).items()}}


def gate_row(net: nn.Module, kind: str, start_gate: dict, pilot: Pilot = Pilot(),
             seeds: list[int] = GATE_SEEDS) -> dict:
    """Chapter 6's gate for ``net`` against the start: its paired wins on the gate's seeds, once per
    kind of training condition (240 pairs, :func:`lunarlab.gate.gate_flights`'s flights)."""
    diff = np.concatenate([[sum(e.rewards.tolist(), 0.0) for e in
                            fly(net, kind, seeds, gate.gate_conditions(k), pilot)] - start_gate[k]
                           for k in CONDITION_KINDS])
    shares = gate.win_shares(diff)
    decided = (f"won by > {gate.NEAR_TIE:g}", f"lost by > {gate.NEAR_TIE:g}")
    return {"gate: won": round(shares["won"], 3), **{k: round(shares[k], 3) for k in decided},
            "gate accepts": shares["won"] >= SelfPlayConfig.gate_share}


def hovered_on_a_wrong_flag(result, perturbation, last: int = 100) -> int:
    """Of ``result``'s hovered flights, those that spent each of their last ``last`` steps with a leg on
    the ground whose flag reads 0 (:mod:`lunarlab.contacts`: Gymnasium drops a foot's flag on a seam of
    the ground), so the pilot saw a lander with a foot in the air."""
    hovered = [e for e in result.episodes if e.outcome == "hovered"]
    return sum(bool(replay_contacts(e, perturbation).groupby("step")["wrong"].any().iloc[-last:].all())
               for e in hovered)


def checkpoint_row(cfg: FineTune, step: int, net: nn.Module, refs: dict, minutes: float,
                   pilot: Pilot = Pilot()) -> dict:
    """One checkpoint, flown by ``pilot``, against chapter 6's bar (:func:`lunarlab.verdicts.robustness_bar`)
    and its gate."""
    suite, nominal = scored(net, cfg.inputs, f"fine-tuned ({cfg.inputs})", refs["seeds"], pilot)
    bar = robustness_bar(suite, nominal, refs["start suite"], refs["start nominal"], refs["expert suite"])
    return {"inputs": cfg.inputs, "seed": cfg.seed, "crash cost": cfg.crash_cost, "average": cfg.average,
            "decay": cfg.decay, "kinds": cfg.kinds, "pilot": pilot.name, "steps": step,
            "minutes": round(minutes, 2),
            "suite failures": sum(r.failures for r in suite.values()),
            "crashed": sum(r.crashed for r in suite.values()), "hovered": sum(r.hovered for r in suite.values()),
            "hovered on a wrong leg flag": sum(hovered_on_a_wrong_flag(r, ROBUSTNESS_SUITE[c])
                                               for c, r in suite.items()),
            "per condition": {c: r.failures for c, r in suite.items()},
            **{f"bar: {test}": row["measured"] for test, row in bar.iterrows()},
            "suite: won": round(gate.win_shares(compare(suite, refs["start suite"]).diff)["won"], 3),
            "nominal": round(nominal.mean, 1), "bar met": bool(bar["met"].all()),
            "bar rows met": int(bar["met"].sum()), **gate_row(net, cfg.inputs, refs["start gate"], pilot, refs["gate seeds"])}


def summary_row(rows: list[dict], expert_failures: int) -> dict:
    late = rows[len(rows) // 2:]
    best = min(rows, key=lambda r: r["suite failures"])
    median = float(np.median([r["suite failures"] for r in late]))
    return {"inputs": rows[0]["inputs"], "seed": rows[0]["seed"], "pilot": rows[0].get("pilot", Pilot().name),
            "median suite failures, second half": median,
            "checkpoints": [r["steps"] for r in late],
            "best checkpoint": {"steps": best["steps"], "suite failures": best["suite failures"]},
            "expert suite failures": expert_failures, "bar (at most half the expert's)": expert_failures / 2,
            "failures met (median)": median <= expert_failures / 2,
            "checkpoints meeting the whole bar": [r["steps"] for r in rows if r["bar met"]],
            "checkpoints the gate accepts": [r["steps"] for r in rows if r["gate accepts"]]}


def run(configs: list[FineTune], episodes: int = 100, progress: bool = True,
        pilots: tuple[Pilot, ...] = (Pilot(),), first: int = 0) -> list[dict]:
    """Every run of ``configs``, each checkpoint scored on ``dev_seeds(episodes, start=first)`` once
    per pilot; prints and returns the summary rows (one per run and pilot)."""
    refs = references(episodes, first)
    expert_failures = sum(r.failures for r in refs["expert suite"].values())
    for name in ("expert", "start"):
        suite = refs[f"{name} suite"]
        print(json.dumps({"agent": name, "suite failures": sum(r.failures for r in suite.values()),
                          "per condition": {c: r.failures for c, r in suite.items()}}), flush=True)
    summaries = []
    for cfg in configs:
        rows, t0 = {p: [] for p in pilots}, time.perf_counter()

        def checkpoint(step, net):
            for p in pilots:
                rows[p].append(checkpoint_row(cfg, step, net, refs, (time.perf_counter() - t0) / 60, p))
                print(json.dumps(rows[p][-1]), flush=True)

        fine_tune(refs["expert"], cfg, checkpoint, progress=progress)
        for p in pilots:
            summaries.append(summary_row(rows[p], expert_failures))
            print(json.dumps(summaries[-1]), flush=True)
    return summaries


def margin_pair(text: str) -> tuple[float, float]:
    """``--margins``' ``M,H``: a margin and a height."""
    try:
        m, h = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a pair M,H of numbers, such as 2,0.25") from None
    return m, h


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inputs", nargs="+", choices=list(EXTRA_INPUTS), default=list(EXTRA_INPUTS))
    parser.add_argument("--seed", type=int, default=0, help="the fine-tuning's training seed")
    parser.add_argument("--steps", type=int, default=1_000_000, help="env steps per run (all envs together)")
    parser.add_argument("--every", type=int, default=100_000, help="env steps between checkpoints")
    parser.add_argument("--crash-cost", type=float, default=0.0,
                        help="extra points a crash costs in training (the bar counts crashes; the return only -100)")
    parser.add_argument("--average", type=float, default=0.0,
                        help="checkpoint a moving average of the weights, at this rate per gradient step (0: none)")
    parser.add_argument("--decay", action="store_true", help="the step size falls linearly to 0 over the run")
    parser.add_argument("--kinds", type=float, nargs=len(CONDITION_KINDS), metavar="W",
                        help=f"weights of the kinds of training condition, in the order {', '.join(CONDITION_KINDS)} "
                             "(default: all alike)")
    parser.add_argument("--margins", nargs="+", type=margin_pair, default=[(0.0, 0.0)], metavar="M,H",
                        help="score each checkpoint once per pilot M,H: the main engine's Q lowered by M in the air "
                             "above height H (0,0: the plain argmax; see Pilot)")
    parser.add_argument("--still", action="store_true",
                        help="every pilot does nothing once standing still on at least one leg flag")
    parser.add_argument("--episodes", type=int, default=100, help="development seeds per condition")
    parser.add_argument("--first-seed", type=int, default=0, metavar="F",
                        help="score on the development seeds from the F-th one, the gate too (0: the "
                             "benchmark's rows and the gate's own seeds; 100: seeds the tuning never saw)")
    parser.add_argument("--no-progress", dest="progress", action="store_false")
    args = parser.parse_args()
    try:
        configs = [FineTune(inputs=kind, seed=args.seed, steps=args.steps, every=args.every,
                            crash_cost=args.crash_cost, average=args.average,
                            decay=args.decay, kinds=tuple(args.kinds) if args.kinds else None)
                   for kind in args.inputs]
        pilots = tuple(dict.fromkeys(Pilot(m, h, still=args.still) for m, h in args.margins))
        dev_seeds(args.episodes, start=args.first_seed)
        gate_seeds(args.first_seed)
    except ValueError as e:
        parser.error(str(e))
    with eval_seeds_locked():
        run(configs, args.episodes, args.progress, pilots, args.first_seed)


if __name__ == "__main__":
    main()
