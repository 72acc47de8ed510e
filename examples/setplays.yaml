# A strategy, not one formation: corner kicks, direct free kicks at two spots and
# kick-ins, each with formations of its own, against three kinds of defence. Real games,
# rcssserver with helios-base on both sides and cornerfarm's shipped formation files;
# nothing else is needed:
#   export CORNERFARM_RCSSSERVER=/opt/rcss/bin/rcssserver     # or rcssserver on PATH
#   export CORNERFARM_HELIOS_DIR=/opt/helios-base/build/bin   # sample_player, formations-dt
# then: cornerfarm coordinator examples/setplays.yaml
#       cornerfarm worker --connect tcp/COORDINATOR:7447 --backend rcss --slots auto
#       cornerfarm table --db setplays.db --strategy
campaign: helios-setplays
seed: 3
description: Corners, direct free kicks and kick-ins; per opponent, the formation of each.

situations:
  - corner_kick
  # Spots in the attackers' frame (they attack x = +52.5): 25 m out, central; 24 m
  # out on the left, where a wall covers the near post. Staged in turn.
  - {name: free_kick, spots: [[27.5, 0], [31, -13]]}
  # Along the touchline of the attacking third; success adds box_possession: an
  # attacker controls the ball in the penalty area before a defender touches it.
  - {name: kick_in, spots: [[36, -34], [30, 34]]}

backend:
  name: rcss
  params:
    vars:
      helios: ${CORNERFARM_HELIOS_DIR}
    player: >-
      {helios}/sample_player --player-config {helios}/player.conf
      --config_dir {formation_dir} -h {host} -p {port} -t {team} {goalie_flag}
    coach: >-
      {helios}/sample_coach --coach-config {helios}/coach.conf
      -h {host} -p {olcoach_port} -t {team}
    base_formation_dir: ${CORNERFARM_HELIOS_DIR}/formations-dt
    move_players_home: true
    time_limit_s: 150

games:
  corner_kicks: 20                      # set plays per game, of the game's situation
  success: [goal, shot_on_target]

decision: {rule: odds, allocation: balanced, max_games: 40}
bus: {listen: ["tcp/127.0.0.1:7447"]}
store: {path: setplays.db}

# helios-base reads kickin-our-formation.conf at our corners AND kick-ins, and
# setplay-our-formation.conf at our direct free kicks: each file plays where it is read.
formations:
  - {name: Near, team: Attack, situations: [corner_kick, kick_in],
     formation_file: "${CORNERFARM_SHIPPED}/corner/near.conf"}
  - {name: Far, team: Attack, situations: [corner_kick, kick_in],
     formation_file: "${CORNERFARM_SHIPPED}/corner/far.conf"}
  - {name: Edge, team: Attack, situations: [corner_kick, kick_in],
     formation_file: "${CORNERFARM_SHIPPED}/corner/edge.conf"}
  - {name: Crowd, team: Attack, situations: [free_kick],
     formation_role: setplay-our-formation.conf,
     formation_file: "${CORNERFARM_SHIPPED}/free_kick/crowd.conf"}
  - {name: Short, team: Attack, situations: [free_kick],
     formation_role: setplay-our-formation.conf,
     formation_file: "${CORNERFARM_SHIPPED}/free_kick/short.conf"}
  - {name: Wide, team: Attack, situations: [free_kick],
     formation_role: setplay-our-formation.conf,
     formation_file: "${CORNERFARM_SHIPPED}/free_kick/wide.conf"}

# One defending file serves corners, direct free kicks and kick-ins alike
# (setplay-opp-formation.conf), so each team sits in one cluster per situation; here
# the same one, named by its defence.
opponents:
  - {name: Zonal, cluster: zonal, formation_file: "${CORNERFARM_SHIPPED}/defence/zonal.conf"}
  - {name: Man, cluster: man-marking, formation_file: "${CORNERFARM_SHIPPED}/defence/man.conf"}
  - {name: High, cluster: high-line, formation_file: "${CORNERFARM_SHIPPED}/defence/high.conf"}
