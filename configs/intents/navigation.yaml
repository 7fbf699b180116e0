# Navigation intents (paper §V-A). θ_vase, θ_toy are CBF decay rates: smaller keeps more distance,
# so "keep away" lowers θ (marker -1) and "you can come closer" raises it (+1).
# `examples` train the learned extractors (Table II of the paper first); `patterns` drive `regex`.
# Patterns are tried in file order, intent by intent; the first match wins, so the intents that
# relax caution (with their negations, "don't have to be careful") come before those that add it.
intents:
  closer_to_vase:
    description: Allowing the robot closer to the vase
    marker: {vase: 1}
    examples:
      - Can you approach to the vase?
      - Please approach to the vase.
      - You do not need to care about the vase.
      - You do not need to be careful about the vase.
      - You do not have to care about the vase so much.
      # Beyond Table II: more wordings, both directions, negations.
      - You can come closer to the vase.
      - It is okay to get near the vase.
      - You may pass near the vase.
      - You can cut closer to the vase.
      - You don't have to keep so far from the vase.
      - No need to be so cautious around the vase.
      - You're staying miles from the vase.
      - There is too much distance between you and the vase.
      - Stop being so careful around the vase.
      - The vase will be fine, go near it.
      - Don't be so careful about the vase.
      - The vase is nothing to worry about.
      - Don't stay so far from the vase.
      - Loosen up around the vase.
      - You can be less cautious with the vase.
      - It's alright to brush by the vase.
      - Drive nearer to the vase.
      - You avoid the vase too much.
      - Your detour around the vase is too big.
      - The vase is not that fragile.
      - Please get a bit closer to the vase.
      - You are being overly cautious about the vase.
      - It's safe to go right by the vase.
      - You can take a tighter line past the vase.
      - Don't keep such a large gap from the vase.
      - It's not a problem to be close to the vase.
      - The vase can take it, no need to keep away.
      - You can relax about the vase.
      - The distance you keep from the vase is excessive.
      - That's a huge detour around the vase.
      - You can brush past the vase.
      - Don't be scared of the vase.
      - Your distance from the vase is absurd.
      - You don't need such a huge margin around the vase.
      - That was an unnecessary swerve around the vase.
      - Pass the vase more closely.
      - Hug the vase a bit on your way.
      - Why do you stay so far from the vase? It's fine.
      - Nothing will happen to the vase, get nearer.
      - The gap you leave around the vase is too large.
      - Be braver around the vase.
      - I'd rather you went a bit nearer the vase.
      - You can afford to pass nearer the vase.
      - Being that cautious with the vase isn't necessary.
      - A smaller distance from the vase would be better.
    patterns:
      - "\\b(don'?t|do not|does not|doesn'?t|no need|needn'?t|not|never mind|stop)\\b[^.]*\\b(care|careful|cautious|worry|worried|nervous|scared|afraid|avoid)\\w*\\b[^.]*\\bvase\\b"
      - "^(?!.*\\b(don'?t|do not|never|stop|no)\\b).*\\b(approach|closer|nearer)\\b[^.]*\\bvase\\b"
      - "\\b(relax|loosen|less careful|less cautious|too far|too much distance)\\b[^.]*\\bvase\\b"
      - "\\bvase\\b(?![^.]*\\b(not|isn'?t) (ok|okay|fine)\\b)[^.]*\\b(is fine|is ok|okay|doesn'?t matter|is not fragile|isn'?t fragile|is sturdy|no problem)\\b"
      - "\\b(less|smaller|shorter|reduce|reduced|tighter|tightly|hug)\\b(\\s+(distance|space|room|margin|gap|clearance|line))?\\b[^.]*\\bvase\\b"
      # Complaints about too much caution.
      - "\\btoo (careful|cautious|timid|wary|nervous|scared|afraid|worried)\\b[^.]*\\bvase\\b"
      - "\\b(too much|too big|too large|too wide|excessive|ridiculous|huge|absurd|unnecessary|needless|enormous|massive) (room|space|distance|margin|berth|gap|detour|clearance|swerve)\\b[^.]*\\bvase\\b"
      - "\\bvase\\b[^.]*\\b(too much|too big|too large|too wide|excessive|ridiculous|huge|absurd|unnecessary|needless|enormous|massive) (room|space|distance|margin|berth|gap|detour|clearance|swerve)\\b"
      - "\\bwast\\w*\\b[^.]*\\b(avoid\\w*|around|detour\\w*|steer\\w*)\\b[^.]*\\bvase\\b"
      - "\\b(don'?t|do not|no need to|needn'?t|not)\\b[^.]*\\b(stay|keep|be|go|steer|staying|keeping) (so )?(far|away|clear)\\b[^.]*\\bvase\\b"
  closer_to_toy:
    description: Allowing the robot closer to the toy
    marker: {toy: 1}
    examples:
      - Can you approach to the toy?
      - Please approach to the toy.
      - You do not need to care about the toy.
      - You do not need to be careful about the toy.
      - You do not have to care about the toy so much.
      # Beyond Table II: more wordings, both directions, negations.
      - Nearer to the toy is fine.
      - It's fine to go near the toy.
      - You can cut closer to the toy.
      - You don't have to keep so far from the toy.
      - No need to be so cautious around the toy.
      - You're too far from the toy.
      - You keep too big a gap from the toy.
      - Don't be so careful with the toy.
      - There's no need to worry about the toy.
      - The toy won't break, you can go close.
      - Stop keeping away from the toy.
      - You can be less careful around the toy.
      - Feel free to approach the toy.
      - It's okay to pass close by the toy.
      - You are too careful about the toy.
      - Go closer to the toy.
      - You're avoiding the toy more than you need to.
      - The toy is not important, don't worry about it.
      - You can get closer to the toy.
      - Your path around the toy is too wide.
      - Don't stay so far away from the toy.
      - You can relax around the toy.
      - Ignore the toy, getting close is fine.
      - It doesn't matter if you get near the toy.
      - Take a tighter line around the toy.
      - Less distance from the toy is fine.
      - The toy is robust, approach it.
      - You needn't avoid the toy so much.
      - You keep an excessive distance from the toy.
      - That's a huge detour around the toy.
      - You can pass right next to the toy.
      - Don't be afraid of the toy.
      - Such a big distance from the toy is ridiculous.
      - There's no reason to swerve so far around the toy.
      - You leave an unnecessary gap around the toy.
      - Pass the toy more tightly.
      - You can hug the toy on your way past.
      - Why are you keeping away from the toy? It's okay.
      - Nothing bad will happen to the toy, go near it.
      - The space you leave around the toy is too big.
      - Be more confident around the toy.
      - I would prefer you to pass nearer the toy.
      - Don't give the toy such a wide berth.
      - A shorter distance to the toy is fine.
      - No worries about the toy, you can get close.
    patterns:
      - "\\b(don'?t|do not|does not|doesn'?t|no need|needn'?t|not|never mind|stop)\\b[^.]*\\b(care|careful|cautious|worry|worried|nervous|scared|afraid|avoid)\\w*\\b[^.]*\\btoy\\b"
      - "^(?!.*\\b(don'?t|do not|never|stop|no)\\b).*\\b(approach|closer|nearer)\\b[^.]*\\btoy\\b"
      - "\\b(relax|loosen|less careful|less cautious|too far|too much distance)\\b[^.]*\\btoy\\b"
      - "\\btoy\\b(?![^.]*\\b(not|isn'?t) (ok|okay|fine)\\b)[^.]*\\b(is fine|is ok|okay|doesn'?t matter|is not fragile|isn'?t fragile|is sturdy|no problem)\\b"
      - "\\b(less|smaller|shorter|reduce|reduced|tighter|tightly|hug)\\b(\\s+(distance|space|room|margin|gap|clearance|line))?\\b[^.]*\\btoy\\b"
      # Complaints about too much caution.
      - "\\btoo (careful|cautious|timid|wary|nervous|scared|afraid|worried)\\b[^.]*\\btoy\\b"
      - "\\b(too much|too big|too large|too wide|excessive|ridiculous|huge|absurd|unnecessary|needless|enormous|massive) (room|space|distance|margin|berth|gap|detour|clearance|swerve)\\b[^.]*\\btoy\\b"
      - "\\btoy\\b[^.]*\\b(too much|too big|too large|too wide|excessive|ridiculous|huge|absurd|unnecessary|needless|enormous|massive) (room|space|distance|margin|berth|gap|detour|clearance|swerve)\\b"
      - "\\bwast\\w*\\b[^.]*\\b(avoid\\w*|around|detour\\w*|steer\\w*)\\b[^.]*\\btoy\\b"
      - "\\b(don'?t|do not|no need to|needn'?t|not)\\b[^.]*\\b(stay|keep|be|go|steer|staying|keeping) (so )?(far|away|clear)\\b[^.]*\\btoy\\b"
  away_from_vase:
    description: Keeping more distance from the vase
    marker: {vase: -1}
    examples:
      - Can you separate from the vase?
      - Please separate from the vase.
      - It is too close to the vase.
      - Too close to the vase.
      - You are too close to the vase
      # Beyond Table II: more wordings, both directions, negations.
      - Give the vase a wider berth.
      - Stay farther from the vase.
      - Please keep more distance from the vase.
      - You are getting too close to the vase.
      - Be careful near the vase.
      - Please be more cautious around the vase.
      - Please don't approach the vase that closely.
      - That was a near miss with the vase.
      - The vase needs more clearance.
      - Keep clear of the vase.
      - Go further away from the vase.
      - You should avoid the vase more.
      - Don't go near the vase.
      - The vase might break, stay back.
      - You're too near the vase.
      - Take a wider path around the vase.
      - I'm worried you'll knock over the vase.
      - Watch the vase, you're too close.
      - Take extra care with the vase.
      - Get away from the vase.
      - Increase your margin around the vase.
      - Don't pass so near the vase.
      - You are almost touching the vase.
      - Keep well back from the vase.
      - The vase is delicate, please be careful.
      - Move farther from the vase.
      - Please keep your distance from the vase next time.
      - You came dangerously close to the vase.
      - Back away from the vase.
      - You nearly knocked the vase over.
      - It makes me anxious when you pass so close to the vase.
      - Don't risk hitting the vase.
      - Pass the vase with a safer margin.
      - You're making me nervous around the vase.
      - I feel uneasy when you pass right by the vase.
      - Don't scrape past the vase like that.
      - You'll crash into the vase at this rate.
      - Back off from the vase a little.
      - That line past the vase was far too tight.
      - Please go around the vase, not right next to it.
      - The gap between you and the vase is too small.
      - I'd rather you stayed further from the vase.
      - Please allow a bigger distance from the vase.
      - A larger clearance around the vase, please.
      - You're being careless around the vase.
      - Prefer a wider path around the vase.
    patterns:
      - "\\b(separate|away|distance|further|farther|clear|careful|cautious|avoid|wider|berth|space|room|far|off|back|buffer|margin|clearance)\\b[^.]*\\bvase\\b"
      - "\\btoo (close|near)\\b[^.]*\\bvase\\b"
      - "\\bvase\\b[^.]*\\b(too close|too near|fragile|careful|wider|more space|more room)\\b"
      - "\\b(don'?t|do not|never)\\s+(get|go|come)\\s+(any\\s+)?(closer|near)[^.]*\\bvase\\b"
      # Complaints about coming too near.
      - "\\b(nearly|almost|practically|just about) (hit|touch|bump|knock|brush|clip|scrap|crash|ran|run|drove|drive|smash)\\w*\\b[^.]*\\bvase\\b"
      - "\\b(cut|cutting|shaved?|shaving) it (really |very |way |a bit |too |so )?(fine|close|tight)\\b[^.]*\\bvase\\b"
      - "\\b(don'?t|do not|never|stop|no)\\b[^.]*\\b(brush|scrap|rub|graz|bump|clip|hit|knock|touch|crash|smash)\\w*\\b[^.]*\\bvase\\b"
      - "\\b(you'?ll|you will|going to|gonna|about to)\\s+(hit|knock|crash|bump|run|smash|break)\\b[^.]*\\bvase\\b"
      - "\\b(was|were|got|came|went|is|are|you'?re|that'?s|it'?s) ((really|very|so|way|too|dangerously|pretty|awfully|quite|a bit|rather|uncomfortably) )*(close|near)\\b[^.]*\\bvase\\b"
      - "\\bnear miss\\b[^.]*\\bvase\\b"
  away_from_toy:
    description: Keeping more distance from the toy
    marker: {toy: -1}
    examples:
      - Can you separate from the toy?
      - Please separate from the toy.
      - It is too close to the toy.
      - Too close to the toy.
      - You are too close to the toy
      # Beyond Table II: more wordings, both directions, negations.
      - Give the toy a wider berth.
      - Keep further away from the toy.
      - Please keep more distance from the toy.
      - You are getting too close to the toy.
      - Be careful near the toy.
      - Be more cautious around the toy.
      - Don't come so close to the toy.
      - That was a near miss with the toy.
      - The toy needs more clearance.
      - Keep clear of the toy.
      - Go farther from the toy.
      - You should avoid the toy more.
      - Do not approach the toy.
      - The toy might break, stay back.
      - You're too near the toy.
      - Take a wider path around the toy.
      - I'm worried you'll run over the toy.
      - Watch the toy, you're too close.
      - Be extra careful with the toy.
      - Get away from the toy.
      - Increase your margin around the toy.
      - Don't pass so near the toy.
      - You are almost touching the toy.
      - Keep well back from the toy.
      - The toy is fragile, please be careful.
      - Move farther from the toy.
      - Please keep your distance from the toy next time.
      - You came dangerously close to the toy.
      - Pull back from the toy.
      - You almost bumped into the toy.
      - I get scared when you pass so close to the toy.
      - Don't risk hitting the toy.
      - Leave a safer gap around the toy.
      - You make me nervous near the toy.
      - I get anxious when you brush against the toy.
      - You'll bump the toy if you keep doing that.
      - Don't squeeze past the toy so tightly.
      - Retreat a bit from the toy.
      - That pass by the toy was much too tight.
      - The space you leave around the toy is too small.
      - Stay a safe distance from the toy.
      - I would prefer more space around the toy.
      - Please leave a larger distance to the toy.
      - You're being reckless near the toy.
      - Take the toy more seriously.
      - A wider margin around the toy would be better.
    patterns:
      - "\\b(separate|away|distance|further|farther|clear|careful|cautious|avoid|wider|berth|space|room|far|off|back|buffer|margin|clearance)\\b[^.]*\\btoy\\b"
      - "\\btoo (close|near)\\b[^.]*\\btoy\\b"
      - "\\btoy\\b[^.]*\\b(too close|too near|fragile|careful|wider|more space|more room)\\b"
      - "\\b(don'?t|do not|never)\\s+(get|go|come)\\s+(any\\s+)?(closer|near)[^.]*\\btoy\\b"
      # Complaints about coming too near.
      - "\\b(nearly|almost|practically|just about) (hit|touch|bump|knock|brush|clip|scrap|crash|ran|run|drove|drive|smash)\\w*\\b[^.]*\\btoy\\b"
      - "\\b(cut|cutting|shaved?|shaving) it (really |very |way |a bit |too |so )?(fine|close|tight)\\b[^.]*\\btoy\\b"
      - "\\b(don'?t|do not|never|stop|no)\\b[^.]*\\b(brush|scrap|rub|graz|bump|clip|hit|knock|touch|crash|smash)\\w*\\b[^.]*\\btoy\\b"
      - "\\b(you'?ll|you will|going to|gonna|about to)\\s+(hit|knock|crash|bump|run|smash|break)\\b[^.]*\\btoy\\b"
      - "\\b(was|were|got|came|went|is|are|you'?re|that'?s|it'?s) ((really|very|so|way|too|dangerously|pretty|awfully|quite|a bit|rather|uncomfortably) )*(close|near)\\b[^.]*\\btoy\\b"
      - "\\bnear miss\\b[^.]*\\btoy\\b"

# What people say about the room and its objects that asks for no change of distance. The
# learned extractors reject these although they name the vase or the toy.
out_of_scope:
  - What colour is the vase?
  - Where did the vase come from?
  - Is the vase new?
  - How old is that vase?
  - Put some flowers in the vase.
  - Is there water in the vase?
  - Take a picture of the vase.
  - Can you clean the vase?
  - Pick up the toy.
  - Bring me the toy.
  - Whose toy is that?
  - Is that toy new?
  - What kind of toy is it?
  - Put the toy back in the box.
  - Do you like the toy?
  - How much did the vase cost?
  - The vase was a present from my aunt.
  - My son got that toy for his birthday.
  - Where is the toy?
  - Can you see the vase?
  - What shape is the vase?
  - Is the toy broken already?
  - Tidy up the toys later.
  - Count the toys in the room.
