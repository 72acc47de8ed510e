# Real corner-kick-only games: rcssserver with helios-base teams on both sides, and the
# set-play formations shipped with cornerfarm (examples/formations/, laid over
# helios-base's own formations-dt directory). Nothing else is needed:
#   export CORNERFARM_RCSSSERVER=/opt/rcss/bin/rcssserver     # or rcssserver on PATH
#   export CORNERFARM_HELIOS_DIR=/opt/helios-base/build/bin   # sample_player, formations-dt
# then: cornerfarm coordinator examples/helios.yaml
#       cornerfarm worker --connect tcp/COORDINATOR:7447 --backend rcss --slots auto
# ${CORNERFARM_SHIPPED} is each worker's own copy of the shipped formation files.
campaign: helios-corners
seed: 1
description: Three corner set-ups (near post, far post, edge of the box) against zonal,
  man-marking and high-line defences, all helios-base players.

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
    # Every team is helios-base's formation directory with one file of ours laid over it.
    base_formation_dir: ${CORNERFARM_HELIOS_DIR}/formations-dt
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

# Our team: one corner file (helios-base reads kickin-our-formation.conf at our corner
# kicks), or a whole formation directory (formation_dir: DIR with all 14 files).
formations:
  - {name: Near, team: Attack, formation_file: "${CORNERFARM_SHIPPED}/corner/near.conf"}
  - {name: Far, team: Attack, formation_file: "${CORNERFARM_SHIPPED}/corner/far.conf"}
  - {name: Edge, team: Attack, formation_file: "${CORNERFARM_SHIPPED}/corner/edge.conf"}

# Opponents: the same helios-base players with a defending file of their own
# (setplay-opp-formation.conf is what helios-base uses to defend a corner); Helios keeps
# helios-base's own.
opponents:
  - {name: Zonal, cluster: zonal, formation_file: "${CORNERFARM_SHIPPED}/defence/zonal.conf"}
  - {name: Helios, cluster: zonal, formation_dir: "${CORNERFARM_HELIOS_DIR}/formations-dt"}
  - {name: Man, cluster: man-marking, formation_file: "${CORNERFARM_SHIPPED}/defence/man.conf"}
  - {name: High, cluster: high-line, formation_file: "${CORNERFARM_SHIPPED}/defence/high.conf"}
