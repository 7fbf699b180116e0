# Driving intents (paper §V-B): the driver reports an obstacle the car's sensors missed. Each
# report raises one of θ = [left_front, front, right_front] by the additive step, which places
# or grows a virtual obstacle at that position relative to the car's pose when the report arrives.
# `examples` train the learned extractors (Table III of the paper first); `patterns` drive `regex`
# (clause by clause, first match in file order wins, so the sided intents come before the
# plain "in front"; `yields_to` drops the front when a side is named too).
intents:
  obstacle_left_front:
    description: Avoiding an obstacle on the left front
    marker: {left_front: 1}
    examples:
      - There is an obstacle on the left front!
      - Something is blocking the left front.
      - Watch out, obstacle ahead on the left!
      - Obstacle detected to the left front.
      - Danger on the left front side.
      - Please avoid the left front.
      - Left front is not clear.
      - Be careful, left front is blocked.
      # Beyond Table III: more wordings and everyday obstacles.
      - A car is parked ahead on the left.
      - There's a pedestrian on the front left.
      - Something is lying in the road on the left side ahead.
      - Look out, debris ahead to the left!
      - There is a bicycle up ahead on the left.
      - Careful, an animal on the left front.
      - A rock is on the road, front left.
      - Obstacle ahead, left side.
      - The left side ahead is blocked.
      - Watch out for the object on the left in front of us.
      - There's a hole in the road ahead on the left.
      - Someone is walking ahead on the left.
      - Something on our left just ahead.
      - Left front, watch out!
      - A stopped vehicle up ahead to the left.
      - There's a traffic cone at the left front.
      - A fallen tree is blocking the left front.
      - I can see an obstacle to the front left.
      - Be careful, something is on the left ahead of us.
      - Hazard on the left front.
      - There is a person standing on the left up ahead.
      - Obstruction ahead on the left-hand side.
      - Something is in the way on the front left.
      - Avoid the thing ahead on the left.
      - Debris has fallen onto the road on the left ahead.
      - There's something on the left side of the road in front of us.
      - Heads up, left front!
      - A branch is lying ahead on our left.
      # Scene reports as people give them: rambling, terse, with fillers.
      - Cyclist front left, give him room.
      - A lorry is parked half in the lane up ahead on the left.
      - Some kids are playing near the road ahead on the left side.
      - There's a dog wandering about on the left just in front of us.
      - Heads up, roadworks coming up on the left.
      - A car door just opened ahead on the left.
      - Oh no, a woman with a pram is stepping out on the left up ahead.
      - So there's like a fallen bin on the left a bit further up.
      - Pothole, left side, coming up.
      - A deer by the road ahead on our left.
    patterns:
      - "\\bleft\\b"
  obstacle_right_front:
    description: Avoiding an obstacle on the right front
    marker: {right_front: 1}
    examples:
      - There is an obstacle on the right front!
      - Something is blocking the right front.
      - Watch out, obstacle ahead on the right!
      - Obstacle detected to the right front.
      - Danger on the right front side.
      - Please avoid the right front.
      - Right front is not clear.
      - Be careful, right front is blocked.
      # Beyond Table III: more wordings and everyday obstacles.
      - A van is parked ahead on the right.
      - There's a pedestrian on the front right.
      - Something is lying in the road on the right side ahead.
      - Look out, debris ahead to the right!
      - There is a motorbike up ahead on the right.
      - Careful, an animal on the right front.
      - A rock is on the road, front right.
      - Obstacle ahead, right side.
      - The right side ahead is blocked.
      - Watch out for the object on the right in front of us.
      - There's a hole in the road ahead on the right.
      - Someone is walking ahead on the right.
      - Something on our right just ahead.
      - Right front, watch out!
      - A broken-down car up ahead to the right.
      - There's a traffic cone at the right front.
      - A fallen tree is blocking the right front.
      - I can see an obstacle to the front right.
      - Be careful, something is on the right ahead of us.
      - Hazard on the right front.
      - There is a person standing on the right up ahead.
      - Obstruction ahead on the right-hand side.
      - Something is in the way on the front right.
      - Avoid the thing ahead on the right.
      - Debris has fallen onto the road on the right ahead.
      - There's something on the right side of the road in front of us.
      - Heads up, right front!
      - A branch is lying ahead on our right.
      # Scene reports as people give them: rambling, terse, with fillers.
      - Cyclist front right, give him room.
      - A lorry is parked half in the lane up ahead on the right.
      - Some kids are playing near the road ahead on the right side.
      - There's a dog wandering about on the right just in front of us.
      - Heads up, roadworks coming up on the right.
      - A car door just opened ahead on the right.
      - Oh no, a man is stepping off the kerb on the right up ahead.
      - So there's like a fallen bin on the right a bit further up.
      - Pothole, right side, coming up.
      - A deer by the road ahead on our right.
    patterns:
      - "\\bright\\b(?!\\s+(in\\s+front|ahead|there|now|away)\\b)"
  obstacle_front:
    description: Avoiding an obstacle in front
    marker: {front: 1}
    # "Ahead, on the left" is the left front: a side named with "ahead" wins over the front.
    yields_to: [obstacle_left_front, obstacle_right_front]
    examples:
      - There is an obstacle right in front!
      - Obstacle ahead!
      - Something is blocking the way ahead.
      - Watch out, obstacle in front.
      - Obstacle detected in front.
      - Danger straight ahead.
      - Please avoid the front.
      - Front is not clear.
      - Be careful, front is blocked.
      # Beyond Table III: more wordings and everyday obstacles.
      - There's a car stopped right ahead of us.
      - A pedestrian is standing in front of the car.
      - Something is lying in the road ahead.
      - Watch out, there's something straight ahead.
      - Watch the debris in front of us.
      - An animal is on the road ahead.
      - A fallen tree is blocking the road ahead.
      - The road ahead is blocked.
      - Careful, an obstacle right in front of us.
      - Obstacle in the middle of the road.
      - Someone is walking in front of us.
      - There's a hole in the road ahead.
      - Something is in the way ahead.
      - Hazard ahead!
      - Look out in front!
      - There is a traffic cone right in front.
      - A stopped vehicle ahead of us.
      - I see something on the road ahead.
      - There's a bicycle in front of us.
      - Danger in front of the car.
      - Obstruction in front.
      - The path ahead is not clear.
      - Avoid the thing in front of us.
      - There's a rock in front of the car.
      - Debris has fallen onto the road in front of us.
      - There's something in the middle of the road ahead.
      - Heads up, straight ahead!
      - A branch is lying right in front of the car.
      # Scene reports as people give them: rambling, terse, with fillers.
      - The car in front has stopped dead.
      - Broken-down lorry dead ahead.
      - There's a dog in our lane just ahead.
      - Somebody is crossing the road right in front of us.
      - A ladder is lying in our path.
      - The traffic ahead has come to a standstill.
      - Oh no, a kid just ran out in front of us.
      - So there's like a big box in the middle of the lane up ahead.
      - Pothole straight ahead, coming up.
      - A deer is standing in the road directly ahead.
      - Debris is scattered across our lane.
      - A broken-down car is sitting in our lane.
      - Something is blocking our lane up ahead.
      - There's water flooding our lane.
      - Watch the pothole in our lane.
    patterns:
      - "\\b(front|frontal|ahead|straight)\\b"
      - "\\b(obstacle|blocked|blocking|something in the (way|road))\\b"

# What drivers say that reports no obstacle: manoeuvres, directions, the car, the trip. The
# learned extractors reject these (they name left and right too).
out_of_scope:
  - Turn left at the next junction.
  - Take the second right after the lights.
  - Move over into the left lane.
  - Change to the right lane when you can.
  - Overtake the car on the right.
  - Merge left after the bridge.
  - Park on the left side of the street.
  - Pull over on the right, please.
  - Keep right at the fork.
  - Take the exit on the left.
  - Which way is the motorway?
  - How far is it to the next town?
  - Are we nearly there?
  - Put the radio on.
  - Turn the heating up.
  - Open the window on my side.
  - Is there a petrol station on this road?
  - Can you speed up a bit?
  - What's the speed limit on this road?
  - Indicate left, please.
  - Use the left lane for the airport.
  - The right lane is for turning.
  - Stay in this lane.
  - Follow the signs for the city centre.
