#version 430

// Exercise G.5, section 1.2: the debug shader that shows normals as colours.

in vec3 v2fColor;
in vec3 v2fNormal;

layout( location = 0 ) out vec3 oColor;

void main()
{
	vec3 normal = normalize(v2fNormal);
	oColor = normal;
}
