; ARIA robot parameters for the p3dx, the lines beliefbot reads (from ARIA's params/p3dx.p
; as listed in the workplace's reference/robots.md). Units: mm, degrees. AngleConvFactor is
; written as in ARIA's files, 0.001534 (2 pi / 4096); the reference's table rounds it to 0.00153.

[General settings]
Class            Pioneer
Subclass         p3dx
RobotRadius      250.00000
RobotWidth       425.00000
RobotLength      511.00000
RobotLengthFront 210.00000
RobotLengthRear  301.00000
MaxRVelocity     500
MaxVelocity      2200
SwitchToBaudRate 38400
AngleConvFactor  0.001534   ; radians per angular unit (2PI/4096)
DistConvFactor   0.48500
VelConvFactor    1.00000
RangeConvFactor  1.00000
DiffConvFactor   0.00560
SonarNum         16

[Sonar]
; SonarUnit index x y heading
SonarUnit 0 69 136 90
SonarUnit 1 114 119 50
SonarUnit 2 148 78 30
SonarUnit 3 166 27 10
SonarUnit 4 166 -27 -10
SonarUnit 5 148 -78 -30
SonarUnit 6 114 -119 -50
SonarUnit 7 69 -136 -90
SonarUnit 8 -157 -136 -90
SonarUnit 9 -203 -119 -130
SonarUnit 10 -237 -78 -150
SonarUnit 11 -255 -27 -170
SonarUnit 12 -255 27 170
SonarUnit 13 -237 78 150
SonarUnit 14 -203 119 130
SonarUnit 15 -157 136 90
