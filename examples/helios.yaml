# Real corner-kick-only games: rcssserver with helios-base teams on both sides.
#
# Each worker needs rcssserver and a helios-base build (sample_player, sample_coach,
# player.conf, coach.conf). Point it at them with environment variables, e.g.
#   export CORNERFARM_RCSSSERVER=/opt/rcss/bin/rcssserver
#   export CORNERFARM_HELIOS_DIR=/opt/helios-base/build/bin
#   export CORNERFARM_FORMATIONS=/data/corner-formations   # F1, F2, F3 below
#   export CORNERFARM_OPPONENTS=/data/corner-defences      # ZoneA, ManA, ... below
# then: cornerfarm coordinator examples/helios.yaml
#       cornerfarm worker --connect tcp/COORDINATOR:7447 --backend rcss --slots auto
campaign: helios-corners
seed: 1
description: Three attacking set-ups against zonal, man-marking and high-line defences.

backend:
  name: rcss
  params:
    rcssserver: rcssserver              # CORNERFARM_RCSSSERVER wins when set
    vars:                               # extra {placeholders}; $VARS are expanded
      helios: ${CORNERFARM_HELIOS_DIR}
    # One helios-base player; {goalie_flag} is -g for number 1 and empty otherwise.
    player: >-
      {helios}/sample_player --player-config {helios}/player.conf
      --config_dir {formation_dir} -h {host} -p {port} -t {team} {goalie_flag}
    coach: >-
      {helios}/sample_coach --coach-config {helios}/coach.conf
      -h {host} -p {olcoach_port} -t {team}
    move_players_home: true             # kick after 15-25 cycles instead of 60-95
    corner_side: alternate              # alternate | top | bottom
    game_log: false                     # true: keep game.rcg.gz in the job's directory
    time_limit_s: 120                   # one game, wall time; it fails beyond
    rules: {capture_grace: 10, shot_min_speed: 1.5, shot_max_x: 51.0}

games:
  corner_kicks: 37
  success: [goal, shot_on_target]       # goals alone are rare: see the README

decision: {rule: paper, allocation: blocks, block_games: 10, max_games: 600}
# The paper's rule. With a proven error bound (at most delta = 0.05 wrong) and about a
# fifth fewer games on the measured real rates: {rule: odds, allocation: balanced}.
bus: {listen: ["tcp/0.0.0.0:7447"]}
store: {path: helios.db}

# Our team: a helios-base formation directory (all 14 files), or one formation file
# laid over a base directory (here the corner set-up of kickin-our-formation.conf).
# Paths expand $VARS on each worker, so every machine can keep the files elsewhere.
formations:
  - {name: F1, team: Attack, formation_dir: "${CORNERFARM_FORMATIONS}/F1"}
  - {name: F2, team: Attack, formation_dir: "${CORNERFARM_FORMATIONS}/F2"}
  - name: F3
    team: Attack
    formation_file: ${CORNERFARM_FORMATIONS}/F3/kickin-our-formation.conf
    base_formation_dir: ${CORNERFARM_HELIOS_DIR}/formations-dt

# Opponents: the same helios-base players with a defending set-up of their own
# (setplay-opp-formation.conf is what helios-base uses to defend a corner).
opponents:
  - {name: ZoneA, cluster: zonal, formation_dir: "${CORNERFARM_OPPONENTS}/ZoneA"}
  - {name: ZoneB, cluster: zonal, formation_dir: "${CORNERFARM_OPPONENTS}/ZoneB"}
  - {name: ManA, cluster: man-marking, formation_dir: "${CORNERFARM_OPPONENTS}/ManA"}
  - {name: ManB, cluster: man-marking, formation_dir: "${CORNERFARM_OPPONENTS}/ManB"}
  - {name: HighA, cluster: high-line, formation_dir: "${CORNERFARM_OPPONENTS}/HighA"}
  - {name: HighB, cluster: high-line, formation_dir: "${CORNERFARM_OPPONENTS}/HighB"}
