# The 15 Human3.6M actions, in the paper's column order, with their table abbreviations and the
# spellings found in the published releases (matching is case-, space- and underscore-insensitive,
# after removing a trailing sub-action number such as " 1" or "_2").
actions:
  - {name: Directions,      short: Dir,    aliases: [directions, direction]}
  - {name: Discussion,      short: Disc,   aliases: [discussion]}
  - {name: Eating,          short: Eat,    aliases: [eating]}
  - {name: Greeting,        short: Greet,  aliases: [greeting]}
  - {name: Phoning,         short: Phone,  aliases: [phoning, phone]}
  - {name: Photo,           short: Photo,  aliases: [photo, takingphoto]}
  - {name: Posing,          short: Pose,   aliases: [posing, pose]}
  - {name: Purchases,       short: Pur,    aliases: [purchases, purchase]}
  - {name: Sitting,         short: Sit,    aliases: [sitting]}
  - {name: SittingDown,     short: SitD,   aliases: [sittingdown]}
  - {name: Smoking,         short: Smoke,  aliases: [smoking]}
  - {name: Waiting,         short: Wait,   aliases: [waiting]}
  - {name: Walking,         short: Walk,   aliases: [walking]}
  - {name: WalkDog,         short: WalkD,  aliases: [walkdog, walkingdog]}
  - {name: WalkTogether,    short: WalkT,  aliases: [walktogether, walkingtogether]}
# Human3.6M action ids (H36M-Toolbox / metadata.xml): 2..16 in this order; 1 is "_ALL".
action_ids: {2: Directions, 3: Discussion, 4: Eating, 5: Greeting, 6: Phoning, 7: Posing, 8: Purchases,
             9: Sitting, 10: SittingDown, 11: Smoking, 12: Photo, 13: Waiting, 14: Walking, 15: WalkDog,
             16: WalkTogether}
split:
  train: [S1, S5, S6, S7, S8]
  test: [S9, S11]
